"""Common random numbers for paired comparisons: same seed, same shared weights and HIQL batches."""

from __future__ import annotations

import numpy as np
import torch
from support import build_agent

from probe.config import defaults as config
from probe.data import datasets
from probe.data.goal_sampling import AgentBatcher, aux_stream

HIQL_KEYS = ("observations", "next_observations", "actions", "value_goals", "low_goals", "high_goals",
             "high_targets", "rewards", "masks")


def _cfg(agent: str, **extra) -> dict:
    cfg = config.agent_config(agent, "pointmaze-medium-navigate-v0")
    cfg.update(actor_hidden=(32, 32), value_hidden=(32, 32), psi_hidden=(16,), head_hidden=(16,), seed=3)
    cfg.update(extra)
    return cfg


def test_same_seed_gives_the_same_weights_in_every_shared_network():
    plain = build_agent(4, 2, _cfg("hiql", rep_dim=100))
    carl = build_agent(4, 2, _cfg("hiql+carl"))
    assert carl.aux is not None and plain.aux is None
    for name in ("goal_rep", "high_actor", "low_actor", "value", "target_value"):
        a, b = getattr(plain, name).state_dict(), getattr(carl, name).state_dict()
        assert a.keys() == b.keys()
        for key in a:
            assert torch.equal(a[key], b[key]), (name, key)
    # a different seed gives different weights; the target heads start as the online ones
    other = build_agent(4, 2, _cfg("hiql", rep_dim=100, seed=4))
    assert not torch.equal(next(iter(other.goal_rep.parameters())), next(iter(plain.goal_rep.parameters())))
    for p, q in zip(plain.value.parameters(), plain.target_value.parameters()):
        assert torch.equal(p, q)
    # HGCBC and HGCBC+CARL differ in rep_dim (10 vs 100), but φ's hidden layers still agree
    h, hc = build_agent(4, 2, _cfg("hgcbc")), build_agent(4, 2, _cfg("hgcbc+carl"))
    assert torch.equal(next(iter(h.goal_rep.parameters())), next(iter(hc.goal_rep.parameters())))


def test_auxiliary_draws_do_not_change_the_hiql_batches(tiny_pointmaze):
    data = datasets.load_dataset(tiny_pointmaze)
    cfg = _cfg("hiql+carl", k=10)
    plain = AgentBatcher(data, cfg, with_segments=False)
    carl = AgentBatcher(data, cfg, with_segments=True)
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    for step in range(5):
        a = plain.sample(rng_a, 16, aux=False)
        b = carl.sample(rng_b, 16, aux=True, aux_rng=aux_stream(7, step))
        for key in HIQL_KEYS:
            assert torch.equal(a[key], b[key]), (step, key)
        assert "aux_goals" in b and "aux_goals" not in a
    # the auxiliary stream is a function of (seed, step) only, and differs between steps and seeds
    assert aux_stream(7, 3).integers(1 << 30) == aux_stream(7, 3).integers(1 << 30)
    assert aux_stream(7, 3).integers(1 << 30) != aux_stream(7, 4).integers(1 << 30)
    assert aux_stream(7, 3).integers(1 << 30) != aux_stream(8, 3).integers(1 << 30)


def test_probe_train_rep_dim_trains_the_matched_control_into_its_own_directory(tmp_path, tiny_pointmaze):
    import json

    from probe.cli.main import main

    out = tmp_path / "runs"
    assert main(["train", "--agent", "hiql", "--rep-dim", "100", "--dataset", str(tiny_pointmaze), "--steps", "2",
                 "--batch-size", "16", "--out", str(out), "--no-progress"]) == 0
    run = out / tiny_pointmaze.name.removesuffix(".npz") / "hiql-rep100" / "seed0"
    assert json.loads((run / "config.json").read_text())["rep_dim"] == 100
    assert not (run.parent.parent / "hiql").exists()
