"""Seeds trained as one batched model (probe.training.seed_stack) against separate runs of each seed.

Seed i of a vectorised run starts from the weights of its separate run, draws the same
batches, and follows it to fp tolerance over a few hundred steps: the only difference is
the rounding of batched (vmapped) vs single matmuls, ~1e-7 relative per step, which the
training loop can amplify; the tolerances below are what 200-300 steps of each kind keep.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from probe.config import defaults as config
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.training.loop import train
from probe.training.runs import load_checkpoint, load_encoder, load_method, read_metrics

QUIET = Runtime(progress=False)  # the runs of these tests draw no progress bars

SEEDS = [0, 3, 5]


def tiny_data(n_traj: int = 8, length: int = 50, seed: int = 0) -> dict:
    """A random compact-layout dataset (trajectories of ``length`` states, 2-d states and actions)."""
    rng = np.random.default_rng(seed)
    n = n_traj * length
    terminals = np.zeros(n, np.float32)
    terminals[length - 1::length] = 1
    terminals[length - 2::length] = 1
    valids = np.ones(n, np.float32)
    valids[length - 1::length] = 0
    obs = np.cumsum(rng.normal(0, 0.1, (n, 2)), axis=0).astype(np.float32)
    return {"observations": obs, "actions": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
            "terminals": terminals, "valids": valids}


def method_cfg(steps: int) -> dict:
    return dict(config.config_for("pointmaze"), k=5, batch_size=32, steps=steps, eval_interval=100, eval_batches=2,
                checkpoint_interval=100, dataset="tiny", dataset_sha256="0", phi_hidden=(32, 32), psi_hidden=(32, 32),
                head_hidden=(32, 32))


def agent_cfg(agent: str, steps: int) -> dict:
    return dict(config.agent_config(agent, "pointmaze-medium-navigate-v0"), k=5, batch_size=32, steps=steps,
                eval_interval=100, eval_batches=2, checkpoint_interval=100, dataset="tiny", dataset_sha256="0",
                actor_hidden=(32, 32), value_hidden=(32, 32), psi_hidden=(32, 32), head_hidden=(32, 32))


def state(directory):
    return load_checkpoint(directory / "checkpoint.pt")["model"]


def assert_runs_match(separate, vectorised, rtol, atol):
    """Same weights (to tolerance) and the same metrics rows' losses, at the same steps."""
    a, b = state(separate), state(vectorised)
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=rtol, atol=atol, msg=lambda m, k=k: f"{k}: {m}")
    rows_a, rows_b = read_metrics(separate / "metrics.jsonl", 10**9), read_metrics(vectorised / "metrics.jsonl", 10**9)
    assert [r["step"] for r in rows_a] == [r["step"] for r in rows_b]
    for ra, rb in zip(rows_a, rows_b):
        for key in ("train_loss", "val_loss"):
            if ra.get(key) is not None:
                assert rb[key] == pytest.approx(ra[key], rel=rtol * 10, abs=atol * 10), (ra["step"], key)


@pytest.mark.slow
@pytest.mark.parametrize("method", ["carl", "multi-action-idm"])
def test_vectorised_method_seeds_match_separate_runs(tmp_path, method):
    data, cfg = tiny_data(), method_cfg(200)
    vec = [tmp_path / "vec" / method / f"seed{s}" for s in SEEDS]
    rows = train([dict(cfg, seed=int(s), method=method) for s in SEEDS], vec, data, data, QUIET)
    assert [r["step"] for r in rows] == [200] * len(SEEDS)
    for s, d in zip(SEEDS, vec):
        sep = tmp_path / "sep" / method / f"seed{s}"
        train([dict(cfg, seed=s, method=method)], [sep], data, data, QUIET)
        assert_runs_match(sep, d, rtol=1e-4, atol=1e-5)
        model, saved = load_method(d)  # an ordinary run directory
        assert saved["seed"] == s and saved["step"] == 200 and saved["method"] == method
        assert json.loads((d / "config.json").read_text())["seed"] == s
    # the seeds really differ from one another (not one model written N times)
    assert not torch.equal(state(vec[0])["phi.net.0.weight"], state(vec[1])["phi.net.0.weight"])


@pytest.mark.slow
def test_vectorised_agent_seeds_match_separate_runs(tmp_path):
    data, cfg = tiny_data(), agent_cfg("hiql+carl", 300)
    vec = [tmp_path / "vec" / f"seed{s}" for s in SEEDS[:2]]
    train([dict(cfg, seed=int(s)) for s in SEEDS[:2]], vec, data, data, QUIET)
    for s, d in zip(SEEDS[:2], vec):
        sep = tmp_path / "sep" / f"seed{s}"
        train([dict(cfg, seed=s)], [sep], data, data, QUIET)
        assert_runs_match(sep, d, rtol=1e-3, atol=1e-4)  # target heads included
        encoder, saved = load_encoder(d)
        assert saved["seed"] == s and saved["step"] == 300


@pytest.mark.slow
def test_a_vectorised_run_resumes_and_a_separate_run_resumes_it(tmp_path):
    data = tiny_data()
    vec = [tmp_path / "carl" / f"seed{s}" for s in SEEDS[:2]]
    train([dict(method_cfg(100), seed=int(s), method="carl") for s in SEEDS[:2]], vec, data, data, QUIET)
    # resumed, batched:
    train([dict(method_cfg(200), seed=int(s), method="carl") for s in SEEDS[:2]], vec, data, data, QUIET)
    train([dict(method_cfg(300), seed=SEEDS[0], method="carl")], [vec[0]], data, data, QUIET)  # resumed alone
    full = tmp_path / "full" / "carl" / f"seed{SEEDS[0]}"
    train([dict(method_cfg(300), seed=SEEDS[0], method="carl")], [full], data, data, QUIET)
    assert_runs_match(full, vec[0], rtol=1e-4, atol=1e-5)  # Adam state carried across both hand-overs


def test_seeds_at_different_steps_are_refused(tmp_path):
    data = tiny_data()
    dirs = [tmp_path / "carl" / f"seed{s}" for s in SEEDS[:2]]
    train([dict(method_cfg(100), seed=SEEDS[0], method="carl")], [dirs[0]], data, data, QUIET)
    with pytest.raises(ProbeError, match="different steps"):
        train([dict(method_cfg(200), seed=int(s), method="carl") for s in SEEDS[:2]], dirs, data, data, QUIET)
    assert not (dirs[1] / "checkpoint.pt").exists()


@pytest.mark.slow
def test_cli_vectorize_writes_every_seeds_run(tmp_path, tiny_pointmaze):
    from probe.cli.main import main

    out = tmp_path / "runs"
    assert main(["train-ablations", "--dataset", str(tiny_pointmaze), "--methods", "carl,single-action-idm",
                 "--seeds", "0-2", "--vectorize", "--steps", "20", "--batch-size", "32", "--k", "5", "--jobs", "1",
                 "--out", str(out), "--no-progress"]) == 0
    for method in ("carl", "single-action-idm"):
        for s in range(3):
            _, saved = load_method(out / tiny_pointmaze.stem / method / f"seed{s}")
            assert saved["seed"] == s and saved["step"] == 20
    assert main(["train", "--dataset", str(tiny_pointmaze), "--agent", "hiql", "--seeds", "0,4", "--vectorize",
                 "--steps", "20", "--batch-size", "32", "--out", str(out), "--no-progress"]) == 0
    for s in (0, 4):
        _, saved = load_encoder(out / tiny_pointmaze.stem / "hiql" / f"seed{s}")
        assert saved["seed"] == s and saved["step"] == 20


def test_cli_vectorize_without_seeds_is_refused(tmp_path, tiny_pointmaze, capsys):
    from probe.cli.main import main

    out = tmp_path / "runs"
    assert main(["train", "--dataset", str(tiny_pointmaze), "--vectorize", "--steps", "5", "--out", str(out)]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert not out.exists() or not any(out.rglob("checkpoint.pt"))
