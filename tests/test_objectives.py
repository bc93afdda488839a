"""Objectives: InfoNCE against a hand computation; every loss falls on a learnable problem."""

import math

import numpy as np
import pytest
import torch

from models import TRAINED_METHODS, build_method, info_nce
from probe.config import defaults as config
from probe.data.segments import window_len


def test_info_nce_matches_hand_computation():
    phi = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    psi = torch.tensor([[3.0, 0.0], [1.0, 1.0]])
    tau = 0.5
    # cosines: row0 = [1, 1/sqrt2], row1 = [0, 1/sqrt2]
    c = 1 / math.sqrt(2)
    l0 = -math.log(math.exp(1 / tau) / (math.exp(1 / tau) + math.exp(c / tau)))
    l1 = -math.log(math.exp(c / tau) / (math.exp(0) + math.exp(c / tau)))
    loss, info = info_nce(phi, psi, tau)
    assert loss.item() == pytest.approx((l0 + l1) / 2, rel=1e-6)
    assert info["accuracy"].item() == 1.0


def test_info_nce_accuracy_is_top1_accuracy():
    torch.manual_seed(0)
    phi, psi = torch.randn(64, 8), torch.randn(64, 8)
    psi[:20] = phi[:20] + 0.01 * torch.randn(20, 8)  # 20 clear positives, the rest mostly wrong
    _, info = info_nce(phi, psi, 0.1)
    logits = torch.nn.functional.normalize(phi, dim=-1) @ torch.nn.functional.normalize(psi, dim=-1).T
    expected = (logits.argmax(dim=1) == torch.arange(64)).float().mean().item()
    assert info["accuracy"].item() == pytest.approx(expected) and 20 / 64 <= expected < 1


def test_info_nce_logits_are_fp32_under_bf16_autocast():
    """bf16 logits near 1/τ are 0.06 apart (ties, a loss unlike the fp32 validation loss): they stay fp32."""
    torch.manual_seed(0)
    phi, psi = torch.randn(64, 8), torch.randn(64, 8)
    psi[:20] = phi[:20] + 0.01 * torch.randn(20, 8)
    ref_loss, ref_info = info_nce(phi, psi, 0.1)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        loss, info = info_nce(phi, psi, 0.1)
        loss_bf, _ = info_nce(phi.bfloat16(), psi.bfloat16(), 0.1)  # as an autocast MLP hands them over
    assert loss.dtype == torch.float32 and torch.equal(loss, ref_loss)
    assert all(torch.equal(info[k], ref_info[k]) for k in ref_info)
    assert torch.equal(loss_bf, info_nce(phi.bfloat16().float(), psi.bfloat16().float(), 0.1)[0])


def test_losses_return_detached_tensors():
    """No .item() inside a step: info holds 0-d tensors without a graph (probe.training.loop converts them
    when it logs)."""
    cfg = dict(config.config_for("pointmaze"), k=4, phi_hidden=(8,), psi_hidden=(8,), head_hidden=(8,), rep_dim=4)
    for method in TRAINED_METHODS:
        model = build_method(method, 2, 2, cfg, window_len=window_len(cfg["k"], cfg["stride"]))
        a = torch.zeros(3, 2 if model.single else 8)
        loss, info = model.loss({"s": torch.zeros(3, 2), "g": torch.ones(3, 2), "a": a})
        assert loss.requires_grad and "loss" in info and info["loss"].item() == loss.item()
        assert all(isinstance(v, torch.Tensor) and v.dim() == 0 and not v.requires_grad for v in info.values())


@pytest.mark.parametrize("method", TRAINED_METHODS)
def test_each_objective_learns_a_small_problem(method):
    """Actions are a deterministic function of (s, g): every loss must drop clearly."""
    cfg = dict(config.config_for("pointmaze"), k=4, phi_hidden=(64, 64), psi_hidden=(64,), head_hidden=(64,),
               rep_dim=16)
    torch.manual_seed(0)
    model = build_method(method, 2, 2, cfg, window_len=window_len(cfg["k"], cfg["stride"]))
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    gen = torch.Generator().manual_seed(0)

    def batch():
        s = torch.rand(128, 2, generator=gen) * 2 - 1
        g = torch.rand(128, 2, generator=gen) * 2 - 1
        a = torch.tanh(torch.cat([g - s, (g - s) * 0.5], dim=1)).repeat(1, 2)
        return {"s": s, "g": g, "a": a[:, :2] if model.single else a}

    fixed = batch()
    first = model.loss(fixed)[0].item()
    for _ in range(150):
        loss, info = model.loss(batch())
        assert set(info) >= {"loss"} and torch.isfinite(info["loss"])
        opt.zero_grad()
        loss.backward()
        opt.step()
    last = model.loss(fixed)[0].item()
    assert last < 0.5 * first, (method, first, last)


def test_random_encoder_has_no_objective():
    cfg = config.config_for("pointmaze")
    model = build_method("random", 2, 2, cfg, window_len=window_len(cfg["k"], cfg["stride"]))
    with pytest.raises(RuntimeError):
        model.loss({"s": torch.zeros(2, 2), "g": torch.zeros(2, 2), "a": torch.zeros(2, 50)})
    assert model.embed(torch.zeros(3, 2), torch.ones(3, 2)).shape == (3, 100)


@pytest.mark.parametrize("method", TRAINED_METHODS)
@pytest.mark.parametrize(("k", "stride"), [(8, 4), (6, 1)])
def test_build_method_window_is_the_index_window(method, k, stride):
    """ψ's input / ξ's output width is SegmentIndex.window_len × action_dim (1 × for single-action)."""
    from probe.data.segments import SegmentBatcher, SegmentIndex

    n, act = 40, 3
    valids = np.ones(n, np.float32)
    valids[[19, 39]] = 0
    data = {"observations": np.random.default_rng(0).standard_normal((n, 2), dtype=np.float32),
            "actions": np.random.default_rng(1).uniform(-1, 1, (n, act)).astype(np.float32), "valids": valids}
    index = SegmentIndex(data, k, stride)
    cfg = dict(config.config_for("pointmaze"), k=k, stride=stride, phi_hidden=(8,), psi_hidden=(8,),
               head_hidden=(8,), rep_dim=4)
    model = build_method(method, 2, act, cfg, window_len=index.window_len)
    width = (1 if model.single else index.window_len) * act
    first = (model.psi.net if model.psi is not None else model.head)
    linears = [m for m in first.modules() if isinstance(m, torch.nn.Linear)]
    assert (linears[0].in_features if model.psi is not None else linears[-1].out_features) == width
    batch = SegmentBatcher(data, index).sample(np.random.default_rng(0), 16, single=model.single)
    assert batch["a"].shape == (16, width)
    assert torch.isfinite(model.loss(batch)[0])


def test_idm_reduction_sum_is_mean_times_window_entries():
    """idm_reduction="sum": the squared L2 norm per sample, averaged over the batch = mean × window·action_dim."""
    k, act = 5, 2
    cfg = dict(config.config_for("pointmaze"), k=k, phi_hidden=(8,), head_hidden=(8,), rep_dim=4)
    assert cfg["idm_reduction"] == "sum"  # the paper's squared norm, the default since 2026-12-18
    g = torch.Generator().manual_seed(0)
    batch = {"s": torch.randn(7, 2, generator=g), "g": torch.randn(7, 2, generator=g),
             "a": torch.randn(7, k * act, generator=g)}
    losses = {}
    for reduction in ("mean", "sum"):
        torch.manual_seed(0)
        model = build_method("multi-action-idm", 2, act, dict(cfg, idm_reduction=reduction), window_len=k)
        losses[reduction] = model.loss(batch)[0].item()
        if reduction == "sum":
            pred = model.head(model.phi(batch["s"], batch["g"]))
            by_hand = ((pred - batch["a"]) ** 2).sum(dim=1).mean().item()
    assert losses["sum"] == pytest.approx(losses["mean"] * k * act, rel=1e-6)
    assert losses["sum"] == pytest.approx(by_hand, rel=1e-6)


def test_idm_reduction_default_and_unknown_value():
    cfg = dict(config.config_for("pointmaze"), phi_hidden=(8,), head_hidden=(8,), rep_dim=4)
    del cfg["idm_reduction"]  # a run saved before the key existed
    assert build_method("single-action-idm", 2, 2, cfg, window_len=25).idm_reduction == "mean"
    with pytest.raises(ValueError, match="idm_reduction"):
        build_method("multi-action-idm", 2, 2, dict(cfg, idm_reduction="l2"), window_len=25)
