"""Pointmaze data with OGBench's oracle protocol (its ``generate_locomaze.py``, navigate).

Protocol, exactly as OGBench: env ``pointmaze-medium-v0`` with ``terminate_at_goal=False``
and ``max_episode_steps=1001``; start cell uniform over free cells; goal uniform over
non-hallway ("vertex") cells; action = unit vector towards
``env.unwrapped.get_oracle_subgoal(xy, goal)`` plus N(0, 0.5) noise, clipped to [-1, 1];
on success a new vertex goal is drawn (navigate); 1000 train + 100 val episodes; each
step records the observation before the step, the action, ``terminals`` (episode end)
and ``info['prev_qpos']`` / ``info['prev_qvel']``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.envs.maze import maze_cells

DEFAULT_EPISODES = 1000  # OGBench: 1000 train episodes (+ 10% validation)
DEFAULT_EPISODE_STEPS = 1001  # OGBench: max_episode_steps=1001
NOISE_STD = 0.5  # OGBench README: pointmaze navigate uses action noise 0.5


def make_env(name: str, episode_steps: int):
    """The OGBench env for a dataset name, set up as OGBench's generator does."""
    from probe.envs import ids as envs

    return envs.make_env(datasets.env_name_for(name), terminate_at_goal=False, max_episode_steps=episode_steps)


def rollout_episode(env, cells: tuple[list, list], noise_std: float = NOISE_STD) -> dict:
    """One navigate episode with the noisy oracle; uses the global ``np.random`` as OGBench.

    Returns the dataset arrays plus diagnostics (``goal_xy``, ``oracle_dir``, ``noise``,
    ``success``) that the tests use to check the protocol.
    """
    all_cells, vertex_cells = cells
    init_ij = all_cells[np.random.randint(len(all_cells))]
    goal_ij = vertex_cells[np.random.randint(len(vertex_cells))]
    ob, _ = env.reset(options=dict(task_info=dict(init_ij=init_ij, goal_ij=goal_ij)))
    u = env.unwrapped
    rec = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel", "goal_xy", "oracle_dir", "noise",
                           "success")}
    done = False
    while not done:
        xy = u.get_xy()
        subgoal_xy, _ = u.get_oracle_subgoal(xy, u.cur_goal_xy)
        direction = subgoal_xy - xy
        direction = direction / (np.linalg.norm(direction) + 1e-6)
        noise = np.random.normal(0, noise_std, direction.shape)
        action = np.clip(direction + noise, -1, 1)
        goal_before = np.array(u.cur_goal_xy, dtype=np.float64)
        next_ob, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        if info["success"]:
            u.set_goal(vertex_cells[np.random.randint(len(vertex_cells))])
        rec["observations"].append(ob)
        rec["actions"].append(action)
        rec["terminals"].append(done)
        rec["qpos"].append(info["prev_qpos"])
        rec["qvel"].append(info["prev_qvel"])
        rec["goal_xy"].append(goal_before)
        rec["oracle_dir"].append(direction)
        rec["noise"].append(noise)
        rec["success"].append(bool(info["success"]))
        ob = next_ob
    return {k: np.asarray(v) for k, v in rec.items()}


DATASET_KEYS = {"observations": np.float32, "actions": np.float32, "terminals": bool, "qpos": np.float32,
                "qvel": np.float32}


def _stack(episodes: list[dict]) -> dict:
    return {k: np.concatenate([ep[k] for ep in episodes]).astype(dt) for k, dt in DATASET_KEYS.items()}


def changed_options(*, seed: int = 0, episodes: int | None = None, episode_steps: int | None = None,
                    **_unused) -> list[str]:
    """The options (as ``--option value, default d``) that make a generation differ from the default."""
    given = {"--seed": (seed, 0), "--episodes": (episodes, DEFAULT_EPISODES),
             "--episode-steps": (episode_steps, DEFAULT_EPISODE_STEPS)}
    return [f"{opt} {value}, default {default}" for opt, (value, default) in given.items()
            if value is not None and int(value) != default]


def generate(name: str, out_dir: Path, *, seed: int = 0, episodes: int | None = None,
             episode_steps: int | None = None, progress: bool = True, **_unused) -> list[Path]:
    """Generate ``<name>.npz``, ``<name>-val.npz`` and ``<name>.meta.json`` in ``out_dir``.

    ``episodes`` train episodes (default 1000) plus ``max(1, episodes // 10)`` validation
    episodes, each ``episode_steps`` long (default 1001).
    """
    from tqdm import tqdm

    episodes = DEFAULT_EPISODES if episodes is None else int(episodes)
    episode_steps = DEFAULT_EPISODE_STEPS if episode_steps is None else int(episode_steps)
    if episodes < 1:
        raise ProbeError(f"--episodes must be at least 1, got {episodes}")
    if episode_steps < 2:
        raise ProbeError(f"--episode-steps must be at least 2, got {episode_steps}")
    val_episodes = max(1, episodes // 10)
    start = time.time()
    np.random.seed(seed)
    env = make_env(name, episode_steps)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    cells = maze_cells(env.unwrapped.maze_map)
    rolled = []
    total = (episodes + val_episodes) * episode_steps
    with tqdm(total=total, desc=f"generating {name}", unit="step", disable=not progress) as bar:
        for _ in range(episodes + val_episodes):
            ep = rollout_episode(env, cells)
            rolled.append(ep)
            bar.update(len(ep["actions"]))
    env.close()
    out_dir = Path(out_dir)
    train_path = out_dir / f"{name}.npz"
    val_path = datasets.val_path_for(train_path)
    pio.write_npz_atomic(val_path, _stack(rolled[episodes:]))
    pio.write_npz_atomic(train_path, _stack(rolled[:episodes]))
    meta = {
        "generator": "probe.data.generate.pointmaze (OGBench generate_locomaze.py protocol, navigate, noisy oracle)",
        "source": "generated",
        "params": {"env": datasets.env_name_for(name), "episodes": episodes, "val_episodes": val_episodes,
                   "episode_steps": episode_steps, "noise_std": NOISE_STD, "terminate_at_goal": False},
        "seed": seed,
        "sha256": {p.name: pio.sha256_file(p) for p in (train_path, val_path)},
        "wall_time_s": round(time.time() - start, 2),
    }
    meta_path = datasets.metadata_path(train_path)
    pio.write_json_atomic(meta_path, meta)
    return [train_path, val_path, meta_path]
