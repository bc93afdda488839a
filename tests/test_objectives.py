"""Objectives: InfoNCE against a hand computation; every loss falls on a learnable problem."""

import math

import numpy as np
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
    assert info["accuracy"] == 1.0


def test_info_nce_accuracy_is_top1_accuracy():
    torch.manual_seed(0)
    phi, psi = torch.randn(64, 8), torch.randn(64, 8)
    psi[:20] = phi[:20] + 0.01 * torch.randn(20, 8)  # 20 clear positives, the rest mostly wrong
    _, info = info_nce(phi, psi, 0.1)
    logits = torch.nn.functional.normalize(phi, dim=-1) @ torch.nn.functional.normalize(psi, dim=-1).T
    expected = (logits.argmax(dim=1) == torch.arange(64)).float().mean().item()
    assert info["accuracy"] == pytest.approx(expected) and 20 / 64 <= expected < 1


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
        assert set(info) >= {"loss"} and np.isfinite(info["loss"])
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
