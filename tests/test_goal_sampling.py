"""OGBench's HGCDataset goal sampling on probe's compact layout: definitions and proportions."""

import json

import numpy as np
import ogbench
import pytest
import torch

from probe.config import defaults as config
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.goal_sampling import AgentBatcher, HGCSampler

N = 200_000  # draws per proportion check: 4 sigma of a proportion is < 0.005


@pytest.fixture(scope="module")
def data(tiny_pointmaze):
    return datasets.load_dataset(tiny_pointmaze)


@pytest.fixture(scope="module")
def cfg():
    return config.agent_config("hiql", "pointmaze-medium-navigate-v0")


def _traj_id(data):
    starts, ends = datasets.dataset_bounds(data)
    return np.repeat(np.arange(len(starts)), ends - starts + 1)


def test_final_states_and_random_goals_match_ogbench_compact_layout(tiny_pointmaze, data, cfg):
    """OGBench trains on the compact layout (impls/utils/env_utils.py, compact_dataset=True): its
    final state terminal_locs[searchsorted(terminal_locs, idxs)] and random-goal set are ours."""
    compact = ogbench.load_dataset(str(tiny_pointmaze), compact_dataset=True)
    assert "next_observations" not in compact
    np.testing.assert_array_equal(data["valids"], compact["valids"])
    np.testing.assert_array_equal(data["terminals"], compact["terminals"])
    terminal_locs = np.flatnonzero(compact["terminals"] > 0)  # s_{L-1} and s_L of every trajectory
    valid_idxs = np.flatnonzero(compact["valids"] > 0)  # OGBench's Dataset.valid_idxs
    sampler = HGCSampler(data, cfg)
    np.testing.assert_array_equal(sampler.valid, valid_idxs)
    np.testing.assert_array_equal(sampler.final[valid_idxs], terminal_locs[np.searchsorted(terminal_locs, valid_idxs)])
    # Dataset.get_subset's next_observations: observations[min(idx + 1, size - 1)] = observations[idx + 1].
    b = sampler.sample(np.random.default_rng(0), 4096)
    np.testing.assert_array_equal(b["next"], np.minimum(b["t"] + 1, len(compact["observations"]) - 1))


def test_final_states_match_ogbench_regular_layout(tiny_pointmaze, data, cfg):
    """OGBench's final state (terminal_locs[searchsorted]) in its regular layout maps to our ``final``."""
    regular = ogbench.load_dataset(str(tiny_pointmaze), compact_dataset=False)
    terminal_locs = np.flatnonzero(regular["terminals"] > 0)
    rows = np.arange(len(regular["observations"]))
    final_rows = terminal_locs[np.searchsorted(terminal_locs, rows)]
    sampler = HGCSampler(data, cfg)
    # Regular row r is compact index r + (trajectory of r): one dropped last state per earlier trajectory.
    traj_of_row = np.searchsorted(terminal_locs, rows)
    compact = rows + traj_of_row
    np.testing.assert_array_equal(sampler.valid, compact)
    np.testing.assert_array_equal(sampler.final[compact], final_rows + traj_of_row)
    np.testing.assert_array_equal(data["observations"][compact], regular["observations"])
    np.testing.assert_array_equal(data["observations"][compact + 1], regular["next_observations"])


def test_value_goal_proportions(data, cfg):
    sampler = HGCSampler(data, cfg)
    rng = np.random.default_rng(0)
    t = sampler.random_states(rng, N)
    g = sampler.sample_goals(rng, t, cfg["value_p_curgoal"], cfg["value_p_trajgoal"], geom=True)
    n_valid, traj = len(sampler.valid), _traj_id(data)
    q = cfg["value_p_trajgoal"] / (1 - cfg["value_p_curgoal"] + 1e-6)
    p_final = np.mean(sampler.final[sampler.valid] == sampler.valid)  # a future goal of a final state is itself
    p_cur = cfg["value_p_curgoal"] + (1 - cfg["value_p_curgoal"]) * (q * p_final + (1 - q) / n_valid)
    assert abs(np.mean(g == t) - p_cur) < 0.005
    # Strictly-future goals of the same trajectory: the trajectory branch, plus random goals that land there.
    ahead = (sampler.final[sampler.valid] - sampler.valid).mean() / n_valid
    p_future = (1 - cfg["value_p_curgoal"]) * (q * (1 - p_final) + (1 - q) * ahead)
    future = (traj[g] == traj[t]) & (g > t)
    assert abs(np.mean(future) - p_future) < 0.005
    # Never a trajectory's last state, never past the last valid one.
    assert np.all(data["valids"][g] > 0)
    assert np.all(g[future] <= sampler.final[t[future]])


def test_geometric_offsets_follow_clipped_geometric(data, cfg):
    sampler = HGCSampler(data, cfg)
    rng = np.random.default_rng(1)
    t = sampler.random_states(rng, N)
    off = sampler.geometric_future(rng, t) - t
    m = sampler.final[t] - t
    p = 1 - cfg["discount"]
    assert np.all((off >= np.minimum(1, m)) & (off <= m))
    expected = np.mean((1 - (1 - p) ** m) / p)  # E[min(Geom(p), m)]
    assert abs(off.mean() - expected) < 4 * off.std() / np.sqrt(N)
    far = m >= 50
    assert abs(np.mean(off[far] == 1) - p) < 0.002  # P(offset = 1) = 1 - γ


def test_uniform_future_goals(data, cfg):
    sampler = HGCSampler(data, cfg)
    rng = np.random.default_rng(2)
    t = sampler.random_states(rng, N)
    g = sampler.uniform_future(rng, t)
    lo, hi = np.minimum(t + 1, sampler.final[t]), sampler.final[t]
    assert np.all((g >= lo) & (g <= hi))
    frac = (g - lo) / np.maximum(hi - lo, 1)
    wide = hi - lo >= 100
    assert abs(frac[wide].mean() - 0.5) < 0.01 and abs(np.mean(frac[wide] < 0.25) - 0.25) < 0.01


def test_hiql_batch_definitions(data, cfg):
    sampler = HGCSampler(data, cfg)
    rng = np.random.default_rng(3)
    b = sampler.sample(rng, N)
    t, final, k = b["t"], sampler.final[b["t"]], cfg["subgoal_steps"]
    np.testing.assert_array_equal(b["next"], t + 1)
    np.testing.assert_array_equal(b["low_goals"], np.minimum(t + k, final))
    np.testing.assert_array_equal(b["high_targets"], np.minimum(t + k, b["high_goals"]))
    traj = _traj_id(data)
    assert np.all(traj[b["high_goals"]] == traj[t]) and np.all(b["high_goals"] >= np.minimum(t + 1, final))
    success = b["value_goals"] == t
    np.testing.assert_array_equal(b["rewards"], np.where(success, 0.0, -1.0))
    np.testing.assert_array_equal(b["masks"], np.where(success, 0.0, 1.0))


def test_random_high_goals_take_the_subgoal_target(data, cfg):
    sampler = HGCSampler(data, dict(cfg, actor_p_trajgoal=0.5, actor_p_randomgoal=0.5))
    b = sampler.sample(np.random.default_rng(4), N)
    traj = _traj_id(data)
    other = traj[b["high_goals"]] != traj[b["t"]]  # only random goals leave the trajectory
    assert 0.35 < other.mean() < 0.5
    np.testing.assert_array_equal(b["high_targets"][other], b["low_goals"][other])


def test_segment_part_uses_the_same_starts(data, cfg):
    batcher = AgentBatcher(data, dict(cfg, k=10))
    b = batcher.sample(np.random.default_rng(5), 64, aux=True)
    assert b["aux_actions"].shape == (64, 10 * 2) and b["aux_goals"].shape == b["observations"].shape
    b1 = batcher.sample(np.random.default_rng(5), 64, aux=True, single=True)
    assert b1["aux_actions"].shape == (64, 2)
    assert b1["aux_actions"].eq(b1["actions"]).all()  # a_t, the first action of the window


def _indexed(lengths, obs_dim=2, act_dim=2):
    """Compact-layout dataset whose observation and action rows hold their own index (actions + 1000)."""
    n = sum(lengths)
    valids = np.ones(n, np.float32)
    valids[np.cumsum(lengths) - 1] = 0
    obs = np.arange(n, dtype=np.float32)[:, None].repeat(obs_dim, 1)
    actions = (np.arange(n, dtype=np.float32) + 1000)[:, None].repeat(act_dim, 1)
    return {"observations": obs, "actions": actions, "valids": valids, "terminals": 1 - valids}


def _ends(data):
    starts, ends = datasets.dataset_bounds(data)
    return np.repeat(ends, ends - starts + 1)  # the last state s_L of each index's trajectory


@pytest.mark.parametrize("interior", [True, False])
def test_auxiliary_goals_and_windows(cfg, interior):
    """Auxiliary goals: s_{t+i}, i in 1..k (interior) or i = k (surface), clipped to the trajectory's
    last state; the window a_t, a_{t+stride}, ... padded with the last recorded action."""
    data = _indexed([60, 9, 3, 40])
    k, stride = 8, 2
    batcher = AgentBatcher(data, dict(cfg, k=k, stride=stride, interior=interior))
    b = batcher.sample(np.random.default_rng(6), 4000, aux=True)
    t = b["observations"][:, 0].numpy().astype(np.int64)
    g = b["aux_goals"][:, 0].numpy().astype(np.int64)
    end = _ends(data)[t]
    assert "aux_observations" not in b  # the segments start at the HIQL starts t
    if interior:
        assert np.all((g > t) & (g <= np.minimum(t + k, end)))
        far = end - t >= k
        assert set(np.unique(g[far] - t[far])) == set(range(1, k + 1))
        near = ~far
        assert near.any() and set(np.unique(end[near] - g[near])) >= {0}  # clipped at s_L
    else:
        np.testing.assert_array_equal(g, np.minimum(t + k, end))
    windows = b["aux_actions"].numpy().reshape(len(t), k // stride, 2)[:, :, 0].astype(np.int64) - 1000
    np.testing.assert_array_equal(windows, np.minimum(t[:, None] + np.arange(0, k, stride), end[:, None] - 1))


def test_auxiliary_segments_draw_after_the_hiql_part(cfg):
    """The RNG order that keeps batches bit-identical: HGCSampler.sample, then one U{1..k} draw per start."""
    data = _indexed([60, 9, 3, 40])
    c = dict(cfg, k=8, stride=1)
    batch = AgentBatcher(data, c).sample(np.random.default_rng(9), 256, aux=True)
    rng = np.random.default_rng(9)
    idx = HGCSampler(data, c).sample(rng, 256)
    i = rng.integers(1, 9, size=256)
    expected = np.minimum(idx["t"] + i, _ends(data)[idx["t"]])
    np.testing.assert_array_equal(batch["observations"][:, 0].numpy(), idx["t"])
    np.testing.assert_array_equal(batch["aux_goals"][:, 0].numpy(), expected)
    np.testing.assert_array_equal(batch["high_goals"][:, 0].numpy(), idx["high_goals"])


def test_auxiliary_segments_from_another_dataset(cfg):
    data, aux_data = _indexed([60, 40]), _indexed([30, 30, 30])
    aux_data["observations"] += 500  # tell the two datasets apart
    batcher = AgentBatcher(data, dict(cfg, k=5), aux_data=aux_data)
    b = batcher.sample(np.random.default_rng(1), 1000, aux=True)
    s = b["aux_observations"][:, 0].numpy().astype(np.int64) - 500
    g = b["aux_goals"][:, 0].numpy().astype(np.int64) - 500
    assert np.all(b["observations"][:, 0].numpy() < 100) and np.all((s >= 0) & (s < 90))
    assert np.all((g > s) & (g <= np.minimum(s + 5, _ends(aux_data)[s])))


def test_no_auxiliary_part_without_segments(cfg):
    batcher = AgentBatcher(_indexed([30]), cfg, with_segments=False)
    assert "aux_goals" not in batcher.sample(np.random.default_rng(0), 8)
    with pytest.raises(ProbeError, match="without segments"):
        batcher.sample(np.random.default_rng(0), 8, aux=True)


@pytest.mark.parametrize("agent", ["hiql+carl", "hiql+multi-action-idm", "hiql+single-action-carl"])
def test_agent_auxiliary_window_matches_the_batches(agent):
    """The agent's ψ/ξ, sized by window_len(k, stride), takes the AgentBatcher's windows (stride 4)."""
    from support import build_agent

    cfg = dict(config.agent_config(agent, "humanoidmaze-medium-navigate-v0"), k=8, subgoal_steps=8,
               actor_hidden=(16,), value_hidden=(16,), psi_hidden=(16,), head_hidden=(16,))
    data = _indexed([40, 30], obs_dim=3, act_dim=2)
    rng = np.random.default_rng(0)  # (index-valued observations with equal columns make φ's norm vanish)
    data.update(observations=rng.standard_normal((70, 3), dtype=np.float32), actions=rng.uniform(-1, 1, (70, 2)))
    agent_model = build_agent(3, 2, cfg)
    b = AgentBatcher(data, cfg).sample(np.random.default_rng(0), 32, aux=True, single=agent_model.single)
    assert b["aux_actions"].shape == (32, (1 if agent_model.single else 2) * 2)
    loss, _ = agent_model.loss(b)
    assert torch.isfinite(loss)


def test_unknown_env_family_is_refused():
    with pytest.raises(ProbeError, match="unknown env family 'visual-antsoccer'"):
        config.agent_config("hiql", "visual-antsoccer-arena-navigate-v0")
    with pytest.raises(ProbeError, match="unknown env family"):
        config.config_for("antsoccer")


def test_ogbench_dataset_type_overrides():
    """OGBench's impls/hyperparameters.sh: HIQL on stitch and explore datasets; HGCBC keeps GCBC's defaults."""
    nav = config.agent_config("hiql+carl", "antmaze-large-navigate-v0")
    stitch = config.agent_config("hiql+carl", "antmaze-large-stitch-v0")
    explore = config.agent_config("hiql", "antmaze-medium-explore-v0")
    assert (nav["actor_p_trajgoal"], nav["actor_p_randomgoal"], nav["high_alpha"]) == (1.0, 0.0, 3.0)
    assert (stitch["actor_p_trajgoal"], stitch["actor_p_randomgoal"], stitch["low_alpha"]) == (0.5, 0.5, 3.0)
    assert (explore["actor_p_trajgoal"], explore["actor_p_randomgoal"]) == (0.0, 1.0)
    assert explore["high_alpha"] == explore["low_alpha"] == 10.0
    hgcbc = config.agent_config("hgcbc", "antmaze-large-stitch-v0")
    assert (hgcbc["actor_p_trajgoal"], hgcbc["actor_p_randomgoal"]) == (1.0, 0.0)
    for c in (stitch, explore):
        HGCSampler(_indexed([30]), c)  # probabilities still sum to 1


def test_configs_have_no_dead_keys_and_share_one_base():
    for cfg in (config.config_for("pointmaze"), config.agent_config("hiql", "pointmaze-medium-navigate-v0")):
        assert "const_std" not in cfg
        assert {k: cfg[k] for k in config.SHARED if k not in ("steps", "batch_size")} == \
            {k: v for k, v in config.SHARED.items() if k not in ("steps", "batch_size")}
    rooms = config.rooms_config("hiql+carl")
    assert "phi_hidden" not in config.ROOMS and tuple(rooms["phi_hidden"]) == tuple(rooms["value_hidden"]) == (256, 256)


def test_agent_run_config_records_the_batch_size(tmp_path, data):
    from probe.core.runtime import Runtime
    from probe.training.loop import train

    cfg = dict(config.agent_config("hiql+carl", "pointmaze-medium-navigate-v0"), k=10, subgoal_steps=10, steps=1,
               actor_hidden=(16,), value_hidden=(16,), psi_hidden=(16,), batch_size=8, eval_interval=1,
               checkpoint_interval=1, dataset="tiny", dataset_sha256="x", seed=0)
    train([cfg], [tmp_path], data, None, Runtime(progress=False))
    assert json.loads((tmp_path / "config.json").read_text())["batch_size"] == 8


def test_method_run_config_records_the_batch_size(tiny_runs):
    from conftest import TINY_BATCH

    configs = sorted(tiny_runs.glob("*/*/seed*/config.json"))
    assert len(configs) == 4
    assert all(json.loads(p.read_text())["batch_size"] == TINY_BATCH for p in configs)
