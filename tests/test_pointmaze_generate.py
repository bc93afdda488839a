"""The generated pointmaze data follows OGBench's oracle protocol, in the real env."""

import json

import numpy as np

from probe.core import io as pio
from probe.data import datasets
from probe.data.generate import pointmaze
from probe.envs.maze import maze_cells


def test_actions_are_clipped_oracle_directions_plus_noise_and_goals_renew():
    env = pointmaze.make_env("pointmaze-medium-navigate-v0", 1001)
    cells = maze_cells(env.unwrapped.maze_map)
    ep = pointmaze.rollout_episode(env, cells, np.random.SeedSequence([3, 0, 0]))
    assert len(ep["actions"]) == 1001 and ep["terminals"][-1] and not ep["terminals"][:-1].any()
    # oracle directions are unit vectors; actions are their noisy, clipped versions
    np.testing.assert_allclose(np.linalg.norm(ep["oracle_dir"], axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(ep["actions"], np.clip(ep["oracle_dir"] + ep["noise"], -1, 1))
    assert 0.4 < ep["noise"].std() < 0.6
    # the oracle direction points at the BFS subgoal of the goal active at that step
    u = env.unwrapped
    for t in (0, 100, 500):
        xy = ep["qpos"][t][:2]
        sub, _ = u.get_oracle_subgoal(xy, ep["goal_xy"][t])
        d = (sub - xy) / (np.linalg.norm(sub - xy) + 1e-6)
        np.testing.assert_allclose(d, ep["oracle_dir"][t], atol=1e-5)
    # navigate: after each success a new vertex goal is drawn
    successes = np.flatnonzero(ep["success"][:-1])
    assert len(successes) > 0, "a noisy oracle reaches at least one goal in 1001 steps"
    changed = [not np.allclose(ep["goal_xy"][t], ep["goal_xy"][t + 1]) for t in successes]
    assert all(changed)
    vertex = {tuple(c) for c in cells[1]}
    assert all(tuple(u.xy_to_ij(g)) in vertex for g in np.unique(ep["goal_xy"], axis=0))
    # the recorded state is the one before the step: the next state follows from the action
    assert np.allclose(ep["observations"][1:200], ep["qpos"][1:200][:, :2], atol=1e-5)


def test_generate_writes_train_val_and_metadata(tiny_pointmaze):
    val = datasets.val_path_for(tiny_pointmaze)
    meta = json.loads(datasets.metadata_path(tiny_pointmaze).read_text())
    assert meta["seed"] == 0 and meta["params"]["noise_std"] == 0.5 and meta["source"] == "generated"
    assert meta["generator_version"] == 2 and "SeedSequence([seed, s, i])" in meta["seeding"]
    assert not (tiny_pointmaze.parent / f"{tiny_pointmaze.name.removesuffix('.npz')}.work").exists()
    assert meta["sha256"][tiny_pointmaze.name] == pio.sha256_file(tiny_pointmaze)
    assert meta["sha256"][val.name] == pio.sha256_file(val)
    train = datasets.load_dataset(tiny_pointmaze)
    assert train["observations"].shape == (6 * 300, 2) and train["actions"].dtype == np.float32
    with np.load(tiny_pointmaze) as raw:
        assert sorted(raw.files) == ["actions", "observations", "qpos", "qvel", "terminals"]
        assert raw["terminals"].dtype == bool and raw["terminals"].sum() == 6
    assert datasets.load_dataset(val)["observations"].shape == (300, 2)


def test_same_seed_same_file(tmp_path, tiny_pointmaze):
    from probe.data.generate import run_generator

    again = run_generator("pointmaze-medium-navigate-v0", tmp_path, seed=0, episodes=6, episode_steps=300,
                          progress=False)
    assert pio.sha256_file(again[0]) == pio.sha256_file(tiny_pointmaze)
