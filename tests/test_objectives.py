"""Objectives: InfoNCE against a hand computation; every loss falls on a learnable problem."""

import math

import pytest
import torch

from models import TRAINED_METHODS, build_method, info_nce
from probe import config
from probe.segments import window_len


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
    """No .item() inside a step: info holds 0-d tensors without a graph (probe.train converts them when it logs)."""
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
    cfg = dict(config.config_for("pointmaze"), k=4, phi_hidden=(64, 64), psi_hidden=(64,), head_hidden=(64,), rep_dim=16)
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
