"""``drop_xy``: φ without the observation's global (x, y), trained, saved, reloaded and resumed."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from models import input_mask
from probe.config import defaults as config
from probe.core.errors import ProbeError
from probe.envs.ids import check_xy_family


def _cfg(**extra):
    cfg = config.config_for("humanoidmaze")
    cfg.update(phi_hidden=(16,), psi_hidden=(16,), head_hidden=(16,), rep_dim=4, **extra)
    return cfg


def test_zero_xy_zeroes_the_first_two_columns_only():
    x = torch.arange(12, dtype=torch.float32).reshape(3, 4) + 1
    z = input_mask.zero_xy(x)
    assert z[:, :2].abs().sum() == 0 and torch.equal(z[:, 2:], x[:, 2:])
    assert x[:, :2].abs().sum() > 0  # the input is not modified


def test_phi_ignores_xy_with_the_key_and_sees_it_without():
    from models import build_method

    s, g = torch.randn(6, 69), torch.randn(6, 69)
    moved_s, moved_g = s.clone(), g.clone()
    moved_s[:, :2] += 7.0
    moved_g[:, :2] -= 3.0
    torch.manual_seed(0)
    masked = build_method("carl", 69, 21, _cfg(drop_xy=True), window_len=25)
    torch.manual_seed(0)
    plain = build_method("carl", 69, 21, _cfg(), window_len=25)
    assert torch.equal(masked.embed(s, g), masked.embed(moved_s, moved_g))
    assert not torch.allclose(plain.embed(s, g), plain.embed(moved_s, moved_g))
    # same parameters, same keys: only the inputs' (x, y) differ, so zeroed inputs agree
    assert list(masked.state_dict()) == list(plain.state_dict())
    zs, zg = input_mask.zero_xy(s), input_mask.zero_xy(g)
    torch.testing.assert_close(masked.embed(s, g), plain.embed(zs, zg))
    # the first layer's weights on (x, y) get no gradient
    loss, _ = masked.loss({"s": s, "g": g, "a": torch.randn(6, 25 * 21)})
    loss.backward()
    w = masked.phi.net[0].weight.grad
    assert w[:, :2].abs().sum() == 0 and w[:, 2:].abs().sum() > 0


def test_drop_xy_is_part_of_a_runs_identity(tmp_path):
    """A run trained with drop_xy reloads with the mask, and is not resumed without the key."""
    from probe.core.runtime import Runtime
    from probe.training.loop import train
    from probe.training.runs import load_method

    rng = np.random.default_rng(0)
    n = 200
    data = {"observations": rng.normal(size=(n, 69)).astype(np.float32),
            "actions": rng.uniform(-1, 1, size=(n, 21)).astype(np.float32),
            "terminals": np.zeros(n, bool)}
    data["terminals"][[99, 199]] = True
    data["valids"] = (~data["terminals"]).astype(np.float32)  # OGBench's compact format: 0 on each last state
    cfg = _cfg(drop_xy=True, k=8, stride=4, steps=4, batch_size=8, eval_interval=2, checkpoint_interval=2,
               seed=0, dataset="humanoidmaze-medium-navigate-v0", dataset_sha256="x")
    run = tmp_path / "humanoidmaze-medium-navigate-v0" / "carl" / "seed0"
    train([dict(cfg, method="carl")], [run], data, None, Runtime(progress=False))
    model, saved = load_method(run)
    assert saved["drop_xy"] is True
    s, g = torch.randn(3, 69), torch.randn(3, 69)
    s2 = s.clone()
    s2[:, :2] += 5
    assert torch.equal(model.embed(s, g), model.embed(s2, g))
    plain = {k: v for k, v in cfg.items() if k != "drop_xy"}
    with pytest.raises(ProbeError, match="drop_xy"):
        train([dict(dict(plain, steps=6), method="carl")], [run], data, None, Runtime(progress=False))


def test_drop_xy_needs_a_maze_family():
    check_xy_family("humanoidmaze")
    with pytest.raises(ProbeError, match="maze"):
        check_xy_family("cube")


@pytest.mark.parametrize("vectorize", [False, True])
def test_train_ablations_drop_xy_trains_its_own_runs(tmp_path, tiny_pointmaze, vectorize):
    from probe.cli.main import main
    from probe.training.runs import load_method

    out = tmp_path / "runs"
    argv = ["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl", "--steps", "20",
            "--batch-size", "16", "--k", "10", "--drop-xy", "--out", str(out), "--no-progress", "--jobs", "1"]
    if vectorize:
        argv += ["--seeds", "0-1", "--vectorize"]
    assert main(argv) == 0
    runs = out / "pointmaze-medium-navigate-v0"
    assert sorted(p.name for p in runs.iterdir()) == ["carl-drop-xy"]  # not the plain carl/ run
    model, cfg = load_method(runs / "carl-drop-xy" / "seed0")
    assert cfg["drop_xy"] is True and cfg["step"] == 20
    s, g = torch.randn(5, 2), torch.randn(5, 2)
    with torch.no_grad():
        assert torch.equal(model.embed(s, g), model.embed(s + 3.0, g - 1.0))  # φ sees no (x, y): pointmaze is all xy
