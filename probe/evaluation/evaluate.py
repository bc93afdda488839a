"""Evaluation of a hierarchical agent in the real OGBench environment (OGBench's ``evaluate``).

For each evaluation task (``env.reset(options=dict(task_id=...))``, five per env) run N
episodes with the agent's deterministic policy (temperature 0, OGBench's evaluation
default): high-level mean subgoal representation, length-normalised, then the low-level
mean action, clipped to [-1, 1]. An episode ends when the env terminates (goal reached)
or truncates (time limit); its success is the env's ``info['success']`` at the last step.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data.observations import is_image_array, pairs_tensor
from probe.envs import ids as envs
from probe.envs.maze import maze_geometry
from probe.evaluation import subgoal_decode
from probe.training.runs import load_agent
from viz.eval_video import DEFAULT_EVERY, EvalVideo
from viz.rerun_eval import write_eval_recording


@dataclasses.dataclass(frozen=True)
class EvalOptions:
    """The options of :func:`evaluate` and :func:`evaluate_run` (``probe eval``); checked when built, each problem a
    one-line ProbeError, before any episode runs."""

    episodes: int = 20  #: episodes per task (the paper's 20)
    tasks: tuple[int, ...] | list[int] | None = None  #: task ids, 1-based (None: every task of the env)
    seed: int = 0  #: seed of the episodes' initial states and of the actors' noise
    temperature: float = 0.0  #: std of both actors' Gaussians (0: their means, OGBench's evaluation default)
    record: bool = False  #: also write every episode's states and subgoals (eval_trajectories.npz, eval.rrd)
    decode_every: int | None = None  #: with record: decode the proposed subgoal every N steps (None: 25)
    decode_candidates: int | None = None  #: with record: waypoints of the run's dataset to decode among (None: 2000)
    video: int = 0  #: an mp4 of the first N episodes (0: none)
    video_every: int | None = None  #: with video: a frame every K steps (None: 4)
    max_steps: int | None = None  #: end an episode after N steps, a failure unless it succeeded (None: the env's limit)

    def __post_init__(self) -> None:
        if self.video < 0:
            raise ProbeError(f"--video must be >= 0 episodes, got {self.video}")
        if self.video_every is not None and self.video_every < 1:
            raise ProbeError(f"--video-every must be at least 1, got {self.video_every}")
        if self.decode_every is not None and self.decode_every < 1:
            raise ProbeError(f"--decode-every must be at least 1, got {self.decode_every}")
        if self.decode_candidates is not None and self.decode_candidates < 1:
            raise ProbeError(f"--decode-candidates must be at least 1, got {self.decode_candidates}")
        if self.max_steps is not None and self.max_steps < 1:
            raise ProbeError(f"--max-steps must be at least 1, got {self.max_steps}")
        if self.episodes < 1:
            raise ProbeError(f"--episodes must be at least 1, got {self.episodes}")


def make_env(env_name: str):
    """An OGBench evaluation env by id (``pointmaze-medium-v0``; see :func:`probe.data.datasets.env_name_for`)."""
    return envs.make_env(env_name)


def episode_seed(seed: int, task_id: int, episode: int) -> int:
    """The env reset seed of one evaluation episode (distinct per task and episode)."""
    return int(seed) * 1_000_003 + int(task_id) * 10_007 + int(episode)


def run_episode(agent, env, task_id: int, seed: int, temperature: float = 0.0, record: bool = False,
                generator: torch.Generator | None = None, on_step=None, max_steps: int | None = None) -> dict:
    """One evaluation episode; returns success, length and (with ``record``) the states and subgoals.

    ``on_step(env, t, done, info)``, if given, is called after the reset (t = 0) and after every
    step t (a video recorder renders the env there). ``max_steps``: the episode ends after that many steps
    (before the env's own time limit).
    """
    # OGBench's maze reset draws its start noise from the global np.random and its warm-up actions from
    # the action space: seed both for a reproducible episode, then give the global state back.
    state = np.random.get_state()
    np.random.seed(seed % 2**32)
    env.action_space.seed(seed)
    try:
        obs, info = env.reset(seed=seed, options=dict(task_id=task_id, render_goal=False))
    finally:
        np.random.set_state(state)
    goal = pairs_tensor(np.asarray(info["goal"])[None])  # a visual env's goal is its rendered frame
    done, length = False, 0
    states, subgoals, xy = [obs], [], [agent_xy(env)]
    if on_step is not None:
        on_step(env, 0, False, info)
    while not done:
        action, z = agent.act(pairs_tensor(np.asarray(obs)[None]), goal, temperature, generator)
        obs, _reward, terminated, truncated, info = env.step(action[0].numpy().astype(np.float64))
        length += 1
        done = bool(terminated or truncated) or (max_steps is not None and length >= max_steps)
        if on_step is not None:
            on_step(env, length, done, info)
        if record:
            states.append(obs)
            subgoals.append(z[0].numpy())
            xy.append(agent_xy(env))
    out = {"success": float(info.get("success", 0.0)), "length": length}
    if record:
        out.update(states=np.asarray(states), subgoals=np.asarray(subgoals), goal=np.asarray(goal[0]))
        if is_image_array(out["states"]):  # what the agent saw, and where it was (a frame has no x, y)
            maze = xy[0] is not None
            out.update(xy=np.asarray(xy, np.float32) if maze else None,
                       goal_xy=np.asarray(env.unwrapped.cur_goal_xy, np.float32) if maze else None)
    return out


def agent_xy(env) -> np.ndarray | None:
    """The agent's (x, y) in a maze env (None in the others): a visual episode's positions for its recording."""
    get_xy = getattr(env.unwrapped, "get_xy", None)
    return np.asarray(get_xy(), np.float32) if get_xy is not None else None


def evaluate(agent, env_name: str, options: EvalOptions | None = None, runtime: Runtime | None = None,
             observer=None) -> dict:
    """Success per task and overall (the mean over tasks) of ``agent`` in the OGBench env ``env_name``, with the
    ``options``' episodes, tasks, seed, temperature and record (default :class:`EvalOptions`); ``runtime``: its
    progress bar (default: shown).

    ``observer(task_id, episode)``, if given, returns each episode's ``on_step`` callback for
    :func:`run_episode` (or None), as :class:`viz.eval_video.EvalVideo` does.
    """
    options = options or EvalOptions()
    runtime = runtime or Runtime()
    episodes, seed, temperature, record = options.episodes, options.seed, options.temperature, options.record
    env = make_env(env_name)
    task_infos = env.unwrapped.task_infos
    tasks = list(options.tasks) if options.tasks else list(range(1, len(task_infos) + 1))
    bad = [t for t in tasks if not 1 <= t <= len(task_infos)]
    if bad:
        raise ProbeError(f"task {bad[0]} does not exist: {env_name} has tasks 1..{len(task_infos)}")
    generator = torch.Generator().manual_seed(seed)
    rows, recorded = [], []
    t0 = time.perf_counter()
    bar = tqdm(total=len(tasks) * episodes, desc="eval", unit="ep", disable=not runtime.progress,
               position=runtime.position, dynamic_ncols=True)
    try:
        for task_id in tasks:
            results = []
            for ep in range(episodes):
                on_step = observer(task_id, ep) if observer is not None else None
                res = run_episode(agent, env, task_id, episode_seed(seed, task_id, ep), temperature, record, generator,
                                  on_step, options.max_steps)
                results.append(res)
                if record:
                    recorded.append(dict(res, task_id=task_id, episode=ep))
                bar.update(1)
            success = float(np.mean([r["success"] for r in results]))
            rows.append({"task_id": task_id, "task_name": task_infos[task_id - 1]["task_name"], "episodes": episodes,
                         "success": success, "mean_length": float(np.mean([r["length"] for r in results]))})
            bar.set_postfix(task=task_id, success=f"{success:.2f}")
    finally:
        bar.close()
        env.close()
    out = {"env": env_name, "episodes_per_task": episodes,
           "temperature": temperature, "seed": seed, "tasks": rows,
           "overall_success": float(np.mean([r["success"] for r in rows])),
           "wall_s": round(time.perf_counter() - t0, 2)}
    if record:
        out["recorded"] = recorded
    return out


def write_trajectories(path: Path, recorded: list[dict]) -> None:
    """Recorded episodes as one npz: per episode ``states_<i>`` (T+1, obs), ``subgoals_<i>`` (T, rep), and
    the arrays ``task_id``, ``episode``, ``success``, ``goal`` (for replays of the agent's paths)."""
    arrays = {"task_id": np.array([r["task_id"] for r in recorded]),
              "episode": np.array([r["episode"] for r in recorded]),
              "success": np.array([r["success"] for r in recorded]), "goal": np.stack([r["goal"] for r in recorded])}
    for i, r in enumerate(recorded):
        arrays[f"states_{i}"] = r["states"] if is_image_array(r["states"]) else r["states"].astype(np.float32)
        arrays[f"subgoals_{i}"] = r["subgoals"].astype(np.float32)
        if r.get("xy") is not None and r["xy"].ndim == 2:
            arrays[f"xy_{i}"] = r["xy"]
    pio.write_npz_atomic(path, arrays)


def evaluate_run(run_dir: Path, options: EvalOptions | None = None, runtime: Runtime | None = None) -> dict:
    """Evaluate the agent of a ``probe train`` run directory and write ``eval.json`` beside its checkpoint.

    With ``options.record``, also ``eval_trajectories.npz`` (every episode's states and proposed subgoal
    representations) and ``eval.rrd`` (:mod:`viz.rerun_eval`: the episodes on the maze, with the
    subgoals proposed every ``decode_every`` steps decoded to positions by
    :mod:`probe.evaluation.subgoal_decode` among ``decode_candidates`` observations of the run's dataset, a
    sample fixed by seed 0 whatever the evaluation seed). With ``video`` N > 0, also
    ``eval_video.mp4`` of the first N episodes (a frame every ``video_every`` steps). Every input is
    checked, the decoding dataset included, before the first episode runs. ``runtime``: its progress bar
    (default: shown).
    """
    options = options or EvalOptions()
    record, video, video_every = options.record, options.video, options.video_every
    decode_every = subgoal_decode.DEFAULT_EVERY if options.decode_every is None else int(options.decode_every)
    decode_candidates = (subgoal_decode.DEFAULT_CANDIDATES if options.decode_candidates is None
                         else int(options.decode_candidates))
    run_dir = Path(run_dir)
    written = ["eval.json"] + (["eval_trajectories.npz", "eval.rrd"] if record else []) + \
        (["eval_video.mp4"] if video else [])
    for name in written:  # a symlink or non-regular file there is refused now, not after the episodes
        pio.check_regular(run_dir / name)
    agent, cfg = load_agent(run_dir)
    if not cfg.get("env_name"):
        raise ProbeError(f"{run_dir} has no OGBench env to evaluate in "
                         "(a `probe rooms` run is evaluated by probe rooms)")
    waypoints = None
    if record and not cfg.get("encoder"):  # subgoals decode among state waypoints; a visual run records frames
        waypoints = subgoal_decode.load_waypoints(cfg.get("dataset_path"), decode_candidates, seed=0,
                                                  obs_dim=cfg["obs_dim"])
    recorder = None
    if video:
        recorder = EvalVideo(run_dir / "eval_video.mp4", video, DEFAULT_EVERY if video_every is None else video_every)
    try:
        with torch.no_grad():
            result = evaluate(agent, cfg["env_name"], options, runtime, recorder)
            t0 = time.perf_counter()
            decoded = [subgoal_decode.decode_subgoals(agent.encoder, r["states"], r["subgoals"], waypoints,
                                                      decode_every) if waypoints is not None else None
                       for r in result.get("recorded", [])]
            decode_s = time.perf_counter() - t0
        if record:
            _write_recording(run_dir, cfg["env_name"], result, decoded, decode_every,
                             0 if waypoints is None else len(waypoints), decode_s)
        if recorder is not None:
            result["video"] = dict(recorder.close(), render_s=round(recorder.seconds, 3))
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    result.update(dataset=cfg["dataset"], agent=cfg["agent"], step=cfg["step"], run_dir=str(run_dir),
                  train_seed=cfg["seed"])
    pio.write_json_atomic(run_dir / "eval.json", result)
    return result


def _write_recording(run_dir: Path, env_name: str, result: dict, decoded: list[dict], decode_every: int,
                     candidates: int, decode_s: float) -> None:
    recorded = result.pop("recorded")
    write_trajectories(run_dir / "eval_trajectories.npz", recorded)
    env = make_env(env_name)
    try:
        maze = maze_geometry(env) if hasattr(env.unwrapped, "maze_map") else None  # manipulation: frames only
    finally:
        env.close()
    t0 = time.perf_counter()
    write_eval_recording(run_dir / "eval.rrd", maze, recorded, decoded)
    result["recording"] = {"decode_every": decode_every, "candidates": int(candidates),
                           "decoded_steps": int(sum(len(d["steps"]) for d in decoded if d is not None)),
                           "decode_s": round(decode_s, 3), "rrd_s": round(time.perf_counter() - t0, 3)}
