"""Pointmaze data with OGBench's oracle protocol (its ``generate_locomaze.py``, navigate).

Protocol, exactly as OGBench: env ``pointmaze-medium-v0`` with ``terminate_at_goal=False``
and ``max_episode_steps=1001``; start cell uniform over free cells; goal uniform over
non-hallway ("vertex") cells; action = unit vector towards
``env.unwrapped.get_oracle_subgoal(xy, goal)`` plus N(0, 0.5) noise, clipped to [-1, 1];
on success a new vertex goal is drawn (navigate); 1000 train + 100 val episodes; each
step records the observation before the step, the action, ``terminals`` (episode end)
and ``info['prev_qpos']`` / ``info['prev_qvel']``.

Bytes identical on every CPU (generator version 2): OGBench's ``direction / (np.linalg.norm(direction)
+ 1e-6)`` goes through BLAS ``ddot``, whose OpenBLAS kernel is chosen per CPU (the SkylakeX
kernel of AVX-512 CPUs fuses the multiply-add, Haswell's does not), and its legacy
``np.random.normal`` calls libm's ``log``, whose glibc variant is chosen per CPU (FMA or not).
Here the norm is Python float arithmetic (correctly rounded on every IEEE machine) and the
noise comes from a ``np.random.Generator`` (ziggurat: no libm call on the returned values but in
its rare tail). Each episode is seeded on its own (:func:`probe.data.generate.episodes.episode_seed`),
so ``--workers`` does not change the bytes either, and every episode runs in a worker process
with glibc's baseline libm (:data:`probe.data.generate.episodes.BASELINE_LIBM`; it changed no
byte of the default dataset, whose physics calls no libm function that matters). studies/README.md,
"Machines and datasets", holds the evidence.
"""

from __future__ import annotations

import math
import shutil
import time
from pathlib import Path

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.generate.episodes import (
    LIBM,
    default_workers,
    episode_path,
    episode_plan,
    episode_seed,
    open_work,
    run_pool,
)
from probe.data.generate.exact import unit_direction
from probe.envs import ids as envs
from probe.envs.maze import maze_cells

DEFAULT_EPISODES = 1000  # OGBench: 1000 train episodes (+ 10% validation)
DEFAULT_EPISODE_STEPS = 1001  # OGBench: max_episode_steps=1001
NOISE_STD = 0.5  # OGBench README: pointmaze navigate uses action noise 0.5
# A spawned worker imports the env stack (~2 s) before its first step (~0.2 ms each): the default
# --workers gives each worker at least this many steps, so small generations run in one worker.
MIN_STEPS_PER_WORKER = 20_000
GENERATOR_VERSION = 2  # 1: one global np.random stream, np.linalg.norm (bytes depended on the CPU)
SEEDING = ("episode i of split s (0 train, 1 val): np.random.SeedSequence([seed, s, i]).spawn(3) -> "
           "(env.reset seed, global np.random seed for OGBench's own reset/goal noise, "
           "np.random.default_rng for start cell, goals and action noise)")


def make_env(name: str, episode_steps: int):
    """The OGBench env for a dataset name, set up as OGBench's generator does."""
    return envs.make_env(datasets.env_name_for(name), terminate_at_goal=False, max_episode_steps=episode_steps)


def rollout_episode(env, cells: tuple[list, list], ss: np.random.SeedSequence, noise_std: float = NOISE_STD) -> dict:
    """One navigate episode with the noisy oracle, a pure function of ``ss`` (whatever ran in ``env`` before).

    Returns the dataset arrays plus diagnostics (``goal_xy``, ``oracle_dir``, ``noise``,
    ``success``) that the tests use to check the protocol.
    """
    all_cells, vertex_cells = cells
    s_env, s_np, s_policy = ss.spawn(3)
    rng = np.random.default_rng(s_policy)
    # OGBench's env draws its start and goal noise from the global numpy RNG.
    np.random.seed(s_np.generate_state(1)[0])
    init_ij = all_cells[rng.integers(len(all_cells))]
    goal_ij = vertex_cells[rng.integers(len(vertex_cells))]
    ob, _ = env.reset(seed=int(s_env.generate_state(1)[0]),
                      options=dict(task_info=dict(init_ij=init_ij, goal_ij=goal_ij)))
    u = env.unwrapped
    rec = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel", "goal_xy", "oracle_dir", "noise",
                           "success")}
    done = False
    while not done:
        xy = u.get_xy()
        subgoal_xy, _ = u.get_oracle_subgoal(xy, u.cur_goal_xy)
        direction = unit_direction(xy, subgoal_xy)
        noise = rng.normal(0.0, noise_std, direction.shape)
        action = np.clip(direction + noise, -1, 1)
        goal_before = np.array(u.cur_goal_xy, dtype=np.float64)
        next_ob, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        if info["success"]:
            u.set_goal(vertex_cells[rng.integers(len(vertex_cells))])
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


def _run_tasks(job: dict, tasks: list, on_steps) -> None:
    """Run ``tasks`` [(split, index)] of ``job`` in this process, each into its episode file."""
    env = make_env(job["name"], job["episode_steps"])
    cells = maze_cells(env.unwrapped.maze_map)
    work = Path(job["work"])
    for split, index in tasks:
        ep = rollout_episode(env, cells, episode_seed(job["seed"], split, index), job["noise_std"])
        pio.write_npz_atomic(episode_path(work, split, index), {k: ep[k].astype(dt) for k, dt in DATASET_KEYS.items()})
        on_steps(len(ep["actions"]))
    env.close()


def _stack(work: Path, split: str, count: int) -> dict:
    episodes = [datasets.read_members(episode_path(work, split, i)) for i in range(count)]
    return {k: np.concatenate([ep[k] for ep in episodes]) for k in DATASET_KEYS}


def changed_options(*, seed: int = 0, episodes: int | None = None, episode_steps: int | None = None,
                    **_unused) -> list[str]:
    """The options (as ``--option value, default d``) that make a generation differ from the default."""
    given = {"--seed": (seed, 0), "--episodes": (episodes, DEFAULT_EPISODES),
             "--episode-steps": (episode_steps, DEFAULT_EPISODE_STEPS)}
    return [f"{opt} {value}, default {default}" for opt, (value, default) in given.items()
            if value is not None and int(value) != default]


def job_params(name: str, seed: int, episodes: int, episode_steps: int) -> dict:
    """What defines a run's episodes, kept in its work dir's ``params.json`` (a resume must match it)."""
    return {"name": name, "generator_version": GENERATOR_VERSION, "seed": int(seed), "episodes": int(episodes),
            "val_episodes": max(1, int(episodes) // 10), "episode_steps": int(episode_steps), "noise_std": NOISE_STD}


def generate(name: str, out_dir: Path, *, seed: int = 0, episodes: int | None = None,
             episode_steps: int | None = None, workers: int | None = None, progress: bool = True,
             **_unused) -> list[Path]:
    """Generate ``<name>.npz``, ``<name>-val.npz`` and ``<name>.meta.json`` in ``out_dir``.

    ``episodes`` train episodes (default 1000) plus ``max(1, episodes // 10)`` validation
    episodes, each ``episode_steps`` long (default 1001), on ``workers`` processes (default: the
    cores this process may use, at most one per ``MIN_STEPS_PER_WORKER`` steps); the bytes depend
    on neither ``workers`` nor the CPU. An interrupted run resumes from the finished episodes in
    ``<out_dir>/<name>.work/``, which is removed once the files are written.
    """
    episodes = DEFAULT_EPISODES if episodes is None else int(episodes)
    episode_steps = DEFAULT_EPISODE_STEPS if episode_steps is None else int(episode_steps)
    if episodes < 1:
        raise ProbeError(f"--episodes must be at least 1, got {episodes}")
    if episode_steps < 2:
        raise ProbeError(f"--episode-steps must be at least 2, got {episode_steps}")
    val_episodes = max(1, episodes // 10)
    if workers is None:
        workers = min(default_workers(), math.ceil((episodes + val_episodes) * episode_steps / MIN_STEPS_PER_WORKER))
    workers = int(workers)
    if workers < 1:
        raise ProbeError(f"--workers must be at least 1, got {workers}")
    start = time.time()
    out_dir = Path(out_dir)
    work = out_dir / f"{name}.work"
    params = job_params(name, seed, episodes, episode_steps)
    open_work(work, params)
    plan = episode_plan(episodes, val_episodes)
    run_pool(dict(params, work=str(work)), plan, _run_tasks, workers=workers, progress=progress)
    train_path = out_dir / f"{name}.npz"
    val_path = datasets.val_path_for(train_path)
    pio.write_npz_atomic(val_path, _stack(work, "val", val_episodes))
    pio.write_npz_atomic(train_path, _stack(work, "train", episodes))
    meta = {
        "generator": "probe.data.generate.pointmaze (OGBench generate_locomaze.py protocol, navigate, noisy oracle)",
        "generator_version": GENERATOR_VERSION,
        "seeding": SEEDING,
        "libm": LIBM,
        "source": "generated",
        "params": {"env": datasets.env_name_for(name), "episodes": episodes, "val_episodes": val_episodes,
                   "episode_steps": episode_steps, "noise_std": NOISE_STD, "terminate_at_goal": False},
        "seed": seed,
        "sha256": {p.name: pio.sha256_file(p) for p in (train_path, val_path)},
        "workers": min(workers, len(plan)),
        "wall_time_s": round(time.time() - start, 2),
    }
    meta_path = datasets.metadata_path(train_path)
    pio.write_json_atomic(meta_path, meta)
    shutil.rmtree(work)
    return [train_path, val_path, meta_path]
