"""Humanoidmaze data from an MPC expert, in OGBench's format.

The expert (``probe.data.generate.humanoid_mpc``) drives the real ``humanoidmaze-<size>-v0`` env
through OGBench's navigate loop: start cell uniform over free cells, goal uniform over
non-hallway cells, new goal on success; the oracle subgoal direction sets the commanded
walking velocity; the gait (forward or backward walking) is resampled over time; the
planner switches to a get-up mode after falls. The recorded action is the executed one
(MPC output plus Gaussian noise, clipped), so the data are dynamics-consistent.

Generation is resumable: every finished episode is written atomically to
``<out_dir>/<name>.work/``; rerunning the same command skips finished episodes. Each
episode is a pure function of (seed, split, index), so a resumed run equals an
uninterrupted one.

Generator version 2 makes the bytes independent of the x86-64 CPU: the norms are Python float
arithmetic (:mod:`probe.data.generate.exact`; version 1 used ``np.linalg.norm``, BLAS ``ddot``), and
the episodes run in worker processes with glibc's baseline libm
(:data:`probe.data.generate.episodes.BASELINE_LIBM`), where version 1 used the CPU's libm variant
(FMA + AVX2 on both machines the project has used). The shipped sample is version 1.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time

import numpy as np

from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data.behaviours import behaviour_stats
from probe.data.generate.episodes import LIBM, episode_path, episode_plan, episode_seed, open_work, run_pool
from probe.data.generate.exact import unit_direction
from probe.envs import ids as envs
from probe.envs.maze import maze_cells

GENERATOR = "probe.data.generate.humanoid (predictive-sampling MPC expert)"
# 1 (the shipped sample; its meta has no generator_version): np.linalg.norm and the CPU's libm variant.
# 2: norms in Python floats, glibc's baseline libm in every worker (bytes independent of the x86-64 CPU).
GENERATOR_VERSION = 2
NOTE = "probe MPC sample, not OGBench's dataset"
# OGBench's humanoidmaze episodes have 2001 steps; probe's default is 1001 (more episode
# starts, hence get-ups, per transition): the plain command runs the shipped sample's protocol and
# parameters (its bytes are version 1's, see GENERATOR_VERSION).
DEFAULT_EPISODE_STEPS = 1001
DEFAULT_TRANSITIONS = 30_000
VAL_FRACTION = 0.1


@dataclasses.dataclass
class ExpertConfig:
    """Behaviour of the expert around the planner; recorded in the metadata."""

    forward_speed: float = 0.9  # m/s
    backward_speed: float = 0.6  # m/s
    backward_prob: float = 0.4
    gait_period_s: tuple = (2.0, 4.0)  # gait held for a uniform duration in this range
    action_noise: float = 0.1


# --- env helpers -------------------------------------------------------------------------


def env_id_for(name: str) -> str:
    """``humanoidmaze-medium-navigate-v0`` -> ``humanoidmaze-medium-v0`` (navigate datasets only)."""
    parts = name.split("-")
    if len(parts) != 4 or parts[0] != "humanoidmaze" or parts[2] != "navigate" or parts[3] != "v0":
        raise ProbeError(f"unsupported humanoid dataset name {name!r}: expected humanoidmaze-<size>-navigate-v0")
    if parts[1] not in ("medium", "large", "giant"):
        raise ProbeError(f"unknown humanoidmaze size {parts[1]!r}: use medium, large or giant")
    return f"humanoidmaze-{parts[1]}-v0"


def make_env(env_id: str, episode_steps: int):
    """The real OGBench env, as OGBench's data generation makes it."""
    return envs.make_env(env_id, terminate_at_goal=False, max_episode_steps=episode_steps)


def subgoal_direction(env) -> np.ndarray:
    """Unit vector from the agent to OGBench's oracle subgoal (the goal itself inside its cell)."""
    u = env.unwrapped
    xy = u.get_xy()
    subgoal_xy, _ = u.get_oracle_subgoal(xy, u.cur_goal_xy)
    if u.xy_to_ij(xy) == u.xy_to_ij(u.cur_goal_xy):
        subgoal_xy = u.cur_goal_xy
    return unit_direction(xy, subgoal_xy)


# --- one episode -------------------------------------------------------------------------


def run_episode(env, planner, expert: ExpertConfig, episode_steps: int, ss: np.random.SeedSequence,
                progress=None) -> dict:
    """Run one navigate episode with the MPC expert; return OGBench-format arrays.

    ``progress``, if given, is called with the number of new steps every few steps.
    """
    # MuJoCo's MPC (~0.1 s) only in the episode workers: planning and assembling the data need none
    from probe.data.generate.humanoid_mpc import GETUP_BELOW_HEAD, WALK_ABOVE_HEAD, WALK_ABOVE_UPRIGHT

    s_env, s_np, s_act, s_exp, s_plan = ss.spawn(5)
    rng = np.random.default_rng(s_exp)
    planner.rng = np.random.default_rng(s_plan)
    planner.reset()
    # OGBench's env draws its goal noise from the global numpy RNG.
    np.random.seed(s_np.generate_state(1)[0])
    env.action_space.seed(int(s_act.generate_state(1)[0]))
    all_cells, vertex_cells = maze_cells(env.unwrapped.maze_map)
    init_ij = all_cells[rng.integers(len(all_cells))]
    goal_ij = vertex_cells[rng.integers(len(vertex_cells))]
    ob, _ = env.reset(seed=int(s_env.generate_state(1)[0]),
                      options=dict(task_info=dict(init_ij=init_ij, goal_ij=goal_ij)))
    u = env.unwrapped
    dt = u.dt
    obs, acts, qpos, qvel, modes, gaits = [], [], [], [], [], []
    mode, facing, speed, gait_left = "getup", 1.0, expert.forward_speed, 0
    for t in range(episode_steps):
        head = u.data.xpos[2, 2]
        up = u.data.xmat[1, 8]
        if mode == "walk" and head < GETUP_BELOW_HEAD:
            mode = "getup"
        elif mode == "getup" and head > WALK_ABOVE_HEAD and up > WALK_ABOVE_UPRIGHT:
            mode = "walk"
        if gait_left <= 0:
            backward = rng.random() < expert.backward_prob
            facing = -1.0 if backward else 1.0
            speed = expert.backward_speed if backward else expert.forward_speed
            gait_left = int(rng.uniform(*expert.gait_period_s) / dt)
        gait_left -= 1
        cmd_vel = speed * subgoal_direction(env)
        a = planner.act(u.model, u.data, cmd_vel, facing, mode)
        a = np.clip(a + rng.normal(0.0, expert.action_noise, a.shape), -1.0, 1.0)
        ob_next, _, terminated, truncated, info = env.step(a)
        obs.append(ob)
        acts.append(a)
        qpos.append(info["prev_qpos"])
        qvel.append(info["prev_qvel"])
        modes.append(mode == "getup")
        gaits.append(facing < 0)
        ob = ob_next
        if info["success"]:
            u.set_goal(goal_ij=vertex_cells[rng.integers(len(vertex_cells))])
        if progress is not None and (t + 1) % 20 == 0:
            progress(20)
    if progress is not None and episode_steps % 20:
        progress(episode_steps % 20)
    terminals = np.zeros(episode_steps, bool)
    terminals[-1] = True
    return dict(
        observations=np.asarray(obs, np.float32),
        actions=np.asarray(acts, np.float32),
        terminals=terminals,
        qpos=np.asarray(qpos, np.float32),
        qvel=np.asarray(qvel, np.float32),
        # Not OGBench keys: the expert's own annotations, kept only in the per-episode files.
        expert_getup=np.asarray(modes, bool),
        expert_backward=np.asarray(gaits, bool),
    )


OGBENCH_KEYS = ("observations", "actions", "terminals", "qpos", "qvel")


# --- the job -----------------------------------------------------------------------------


def _run_tasks(job: dict, tasks: list, on_steps) -> None:
    """Run ``tasks`` [(split, index)] of ``job`` in this process, skipping finished episodes."""
    # MuJoCo's MPC (~0.1 s) only in the episode workers: planning and assembling the data need none
    from probe.data.generate.humanoid_mpc import MPCPlanner, PlannerConfig

    work = pathlib.Path(job["work"])
    env = make_env(job["env_id"], job["episode_steps"])
    planner = MPCPlanner(env.unwrapped.fullpath, PlannerConfig(**job["planner"]), np.random.default_rng(0))
    expert = ExpertConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in job["expert"].items()})
    for split, index in tasks:
        path = episode_path(work, split, index)
        if path.exists():
            continue
        t0 = time.time()
        ep = run_episode(env, planner, expert, job["episode_steps"], episode_seed(job["seed"], split, index),
                         progress=on_steps)
        ep["wall_time_s"] = np.float64(time.time() - t0)
        pio.write_npz_atomic(path, ep)
    env.close()


def _job_params(name, seed, train_episodes, val_episodes, episode_steps, planner, expert) -> dict:
    return dict(
        name=name,
        generator_version=GENERATOR_VERSION,
        env_id=env_id_for(name),
        seed=int(seed),
        train_episodes=int(train_episodes),
        val_episodes=int(val_episodes),
        episode_steps=int(episode_steps),
        planner=dataclasses.asdict(planner),
        expert={k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(expert).items()},
    )


def changed_options(*, seed: int = 0, episodes: int | None = None, transitions: int | None = None,
                    episode_steps: int | None = None, **_unused) -> list[str]:
    """The options that make a generation differ from the default (the shipped sample's: seed 0,
    ceil(30,000 / 1001) = 30 train episodes of 1001 steps), as ``--option value, default d``."""
    steps = int(episode_steps or DEFAULT_EPISODE_STEPS)
    default_episodes = math.ceil(DEFAULT_TRANSITIONS / DEFAULT_EPISODE_STEPS)
    train = int(episodes) if episodes is not None else math.ceil(int(transitions or DEFAULT_TRANSITIONS) / steps)
    out = [f"--seed {seed}, default 0"] if int(seed) != 0 else []
    if steps != DEFAULT_EPISODE_STEPS:
        out.append(f"--episode-steps {steps}, default {DEFAULT_EPISODE_STEPS}")
    if train != default_episodes:
        given = f"--episodes {episodes}" if episodes is not None else f"--transitions {transitions}"
        out.append(f"{given}: {train} train episodes, default {default_episodes}")
    return out


@dataclasses.dataclass(frozen=True)
class GenerateOptions:
    """What :func:`generate` makes (``probe data generate`` for a humanoidmaze dataset); None: the default."""

    seed: int = 0  #: seed of the episodes (start, goal and the planner's noise)
    episodes: int | None = None  #: train episodes (None: ceil(transitions / episode_steps))
    transitions: int | None = None  #: train transitions (None: DEFAULT_TRANSITIONS)
    episode_steps: int | None = None  #: steps per episode (None: DEFAULT_EPISODE_STEPS)
    workers: int | None = None  #: worker processes; the bytes do not depend on it (None: 1)
    planner: dict | None = None  #: fields of PlannerConfig to override (tests use tiny planners)
    expert: dict | None = None  #: fields of ExpertConfig to override
    partial_ok: bool = False  #: assemble the files from the finished episodes (at least one per split)


def generate(name: str, out_dir: pathlib.Path, options: GenerateOptions | None = None, *, progress: bool = True,
             **fields) -> list[pathlib.Path]:
    """Generate ``<out_dir>/<name>.npz``, ``<name>-val.npz`` and ``<name>.meta.json`` with the MPC expert.

    ``options`` (:class:`GenerateOptions`), or its ``fields`` as keywords, as
    :func:`probe.data.generate.run_generator` passes them (the keywords a generator does not use are ignored).
    Train episodes: ``episodes`` if given, else ``ceil(transitions / episode_steps)``;
    validation episodes: about 10% of that (at least 1). ``planner`` / ``expert`` override
    fields of :class:`PlannerConfig` / :class:`ExpertConfig` (tests use tiny planners).
    With ``partial_ok``, the files are assembled from whatever episodes are finished
    (at least one per split) and the metadata says ``partial: true``; otherwise the
    function first runs the missing episodes. Returns the written paths.
    """
    known = {f.name for f in dataclasses.fields(GenerateOptions)}
    options = options or GenerateOptions(**{key: v for key, v in fields.items() if key in known})
    seed, episodes, transitions = options.seed, options.episodes, options.transitions
    episode_steps, workers, partial_ok = options.episode_steps, options.workers, options.partial_ok
    planner, expert = options.planner, options.expert
    # MuJoCo's MPC (~0.1 s) only in the episode workers: planning and assembling the data need none
    from probe.data.generate.humanoid_mpc import PlannerConfig

    env_id_for(name)
    episode_steps = int(episode_steps or DEFAULT_EPISODE_STEPS)
    if episode_steps < 2:
        raise ProbeError("--episode-steps must be at least 2")
    if episodes is not None:
        train_episodes = int(episodes)
    else:
        train_episodes = math.ceil(int(transitions or DEFAULT_TRANSITIONS) / episode_steps)
    if train_episodes < 1:
        raise ProbeError("need at least one training episode")
    val_episodes = max(1, round(VAL_FRACTION * train_episodes))
    workers = int(workers or 1)
    if workers < 1:
        raise ProbeError("--workers must be at least 1")
    try:
        pcfg = PlannerConfig(**(planner or {}))
        ecfg = ExpertConfig(**(expert or {}))
    except TypeError as e:
        raise ProbeError(f"bad planner/expert option: {e}") from None

    out_dir = pathlib.Path(out_dir)
    work = out_dir / f"{name}.work"
    params = _job_params(name, seed, train_episodes, val_episodes, episode_steps, pcfg, ecfg)
    open_work(work, params)
    job = dict(params, work=str(work))

    t_start = time.time()
    if not partial_ok:
        run_pool(job, episode_plan(train_episodes, val_episodes), _run_tasks, workers=workers, progress=progress,
                 unit="tr")
    return assemble(name, out_dir, work, params, wall_time_s=time.time() - t_start, partial_ok=partial_ok)


def _done(work: pathlib.Path, plan: list) -> list:
    return [t for t in plan if episode_path(work, *t).exists()]


def assemble(name: str, out_dir: pathlib.Path, work: pathlib.Path, params: dict, *, wall_time_s: float,
             partial_ok: bool = False) -> list[pathlib.Path]:
    """Concatenate finished episodes into OGBench's train/val files plus metadata."""
    plan = episode_plan(params["train_episodes"], params["val_episodes"])
    done = _done(work, plan)
    partial = len(done) < len(plan)
    if partial and not partial_ok:
        raise RuntimeError(f"{len(plan) - len(done)} episodes are missing in {work}")
    paths, sha, counts, gen_wall = [], {}, {}, 0.0
    for split, suffix in (("train", ""), ("val", "-val")):
        eps = sorted(i for s, i in done if s == split)
        if not eps:
            raise ProbeError(f"no finished {split} episode in {work} yet")
        arrays = {k: [] for k in OGBENCH_KEYS}
        for i in eps:
            with np.load(episode_path(work, split, i)) as z:
                for k in OGBENCH_KEYS:
                    arrays[k].append(z[k])
                gen_wall += float(z["wall_time_s"])
        arrays = {k: np.concatenate(v) for k, v in arrays.items()}
        path = pathlib.Path(out_dir) / f"{name}{suffix}.npz"
        pio.write_npz_atomic(path, arrays)
        paths.append(path)
        sha[path.name] = pio.sha256_file(path)
        counts[split] = dict(episodes=len(eps), transitions=int(len(arrays["terminals"])))
    meta = dict(
        generator=GENERATOR,
        generator_version=params.get("generator_version", 1),
        libm=LIBM,
        note=NOTE,
        source="generated",
        name=name,
        env_id=params["env_id"],
        params=params,
        seed=params["seed"],
        sha256=sha,
        wall_time_s=round(wall_time_s, 1),
        episode_wall_time_s=round(gen_wall, 1),
        counts=counts,
        partial=partial,
        transitions=counts["train"]["transitions"],
        planned_episodes=dict(train=params["train_episodes"], val=params["val_episodes"]),
        # Episode wall time is the time the workers spent; transitions per hour of one worker.
        transitions_per_worker_hour=round(3600 * sum(c["transitions"] for c in counts.values()) / max(gen_wall, 1e-9)),
        command=(f"probe data generate {name} --episodes {params['train_episodes']} "
                 f"--episode-steps {params['episode_steps']} --seed {params['seed']}"),
    )
    try:
        with np.load(paths[0]) as z:
            meta["behaviour_stats"] = behaviour_stats(z["qpos"], z["qvel"], z["terminals"])
    except Exception as e:  # noqa: BLE001 - stats are informative, never block writing the data
        meta["behaviour_stats_error"] = repr(e)
    meta_path = pathlib.Path(out_dir) / f"{name}.meta.json"
    pio.write_json_atomic(meta_path, meta)
    paths.append(meta_path)
    return paths
