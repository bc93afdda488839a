"""Tiny humanoid data and runs shared by the neighbours tests (random controls in the real
``humanoidmaze-medium-v0`` env, OGBench format).

Each episode starts from an upright standing pose at a random free cell (OGBench's own reset
drops the humanoid from 1.5 m in a random orientation), so that the file holds falls.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TINY_HUMANOID_EPISODES = 4  # train episodes (+1 val)
TINY_HUMANOID_STEPS = 120  # steps per episode
TINY_K = 16  # segment horizon of the tiny runs (stride 4)
TINY_TRAIN_STEPS = 30
_CACHE: dict = {}


def humanoid_episodes(n: int, steps: int, seed: int) -> dict:
    """OGBench-format arrays of ``n`` episodes of ``steps`` random-control steps each."""
    import gymnasium
    import ogbench.locomaze  # noqa: F401

    env = gymnasium.make("humanoidmaze-medium-v0", max_episode_steps=steps)
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel")}
    # OGBench's humanoid reset draws from the global np.random too: seed it here (and put it back after), so the
    # tiny file is the same whichever test makes it first
    global_state = np.random.get_state()
    np.random.seed(seed)
    try:
        _roll(env, n, steps, seed, rng, out)
    finally:
        np.random.set_state(global_state)
    env.close()
    return {k: np.asarray(v, dtype=bool if k == "terminals" else np.float32) for k, v in out.items()}


def _roll(env, n: int, steps: int, seed: int, rng: np.random.Generator, out: dict) -> None:
    for e in range(n):
        env.reset(seed=seed * 100 + e)
        u = env.unwrapped
        qpos = u.init_qpos.copy()
        qpos[:2] = u.data.qpos[:2]
        qpos[2] = 1.4
        u.set_state(qpos, np.zeros(u.model.nv))
        ob = u.get_ob() if hasattr(u, "get_ob") else u._get_obs()
        for t in range(steps):
            a = np.clip(rng.normal(0, 0.3, env.action_space.shape), -1, 1).astype(np.float32)
            nob, _, _, _, info = env.step(a)
            out["observations"].append(ob)
            out["actions"].append(a)
            out["terminals"].append(t == steps - 1)
            out["qpos"].append(info["prev_qpos"])
            out["qvel"].append(info["prev_qvel"])
            ob = nob


def tiny_humanoid_file(tmp_path_factory) -> Path:
    """Train file ``humanoidmaze-medium-navigate-v0.npz`` (val file beside it), made once."""
    if "data" not in _CACHE:
        d = tmp_path_factory.mktemp("humanoid")
        path = d / "humanoidmaze-medium-navigate-v0.npz"
        np.savez_compressed(path, **humanoid_episodes(TINY_HUMANOID_EPISODES, TINY_HUMANOID_STEPS, 0))
        np.savez_compressed(d / "humanoidmaze-medium-navigate-v0-val.npz",
                            **humanoid_episodes(1, TINY_HUMANOID_STEPS, 1))
        _CACHE["data"] = path
    return _CACHE["data"]


def tiny_humanoid_runs(tmp_path_factory) -> Path:
    """Runs directory with CARL trained briefly (k = TINY_K) on the tiny humanoid file."""
    if "runs" not in _CACHE:
        import torch

        from probe.cli.main import main

        path = tiny_humanoid_file(tmp_path_factory)
        out = tmp_path_factory.mktemp("humanoid-runs")
        threads = torch.get_num_threads()
        torch.set_num_threads(1)  # 2 shared cores: more threads only oversubscribe
        try:
            rc = main(["train-ablations", "--dataset", str(path), "--k", str(TINY_K), "--methods", "carl",
                       "--steps", str(TINY_TRAIN_STEPS), "--batch-size", "32", "--out", str(out), "--no-progress"])
        finally:
            torch.set_num_threads(threads)
        assert rc == 0
        _CACHE["runs"] = out
    return _CACHE["runs"]
