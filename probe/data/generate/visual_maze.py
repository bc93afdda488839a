"""A visual maze dataset rendered from a state dataset: OGBench's visual camera at every step, replayed from qpos.

``probe data generate visual-humanoidmaze-medium-navigate-v0`` makes the env as OGBench does
(``gymnasium.make('visual-humanoidmaze-medium-v0')``: 64x64 frames from the ``back`` camera, the floor coloured by
position), sets each step's state of the source dataset (``env.unwrapped.set_state(qpos, qvel)``, which runs
MuJoCo's forward kinematics and nothing else: no physics step) and renders it. The source is the state twin's
dataset, by default the MPC sample shipped in probe/data/samples (``--source PATH`` for another, beside its
``-val.npz``). ``actions``, ``terminals``, ``qpos`` and ``qvel`` are the source's bytes, so behaviour labels and
replays work and every row (and segment index) is the state dataset's; ``observations`` are the frames, uint8
``(steps, 64, 64, 3)``, stored uncompressed (``np.savez``) so that they are memory-mapped, not loaded.

Each source trajectory is one episode of :mod:`probe.data.generate.episodes`' pool: rendered in a worker process
and written to ``<out>/<name>.work/`` when it is done, so a rerun resumes and ``--workers`` does not change the
bytes. A frame is a pure function of the source state and the renderer; the metadata records the renderer
(``GL_RENDERER``, e.g. llvmpipe), the GL backend and MuJoCo's version, with the source's sha256.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import time

import numpy as np

from probe.config.defaults import base_family
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.data import datasets
from probe.data.frames.checks import FRAME_SHAPE
from probe.data.generate.episodes import LIBM, episode_path, episode_plan, open_work, run_pool
from probe.data.generate.stored_npz import write_stored_npz

GENERATOR = "probe.data.generate.visual_maze (OGBench's visual camera, replayed from a state dataset's qpos and qvel)"
GENERATOR_VERSION = 1
TAKES_SOURCE = True  # ``--source PATH`` (probe.data.generate.run_generator passes it)
SOURCE_KEYS = ("actions", "terminals", "qpos", "qvel")  # copied byte for byte from the source
PROGRESS_EVERY = 20  # frames between progress reports


def state_name(name: str) -> str:
    """``visual-humanoidmaze-medium-navigate-v0`` -> ``humanoidmaze-medium-navigate-v0`` (the source's name)."""
    family = datasets.env_family(name)
    if family != "visual-humanoidmaze" or not datasets.can_generate(name):
        raise ProbeError(f"probe renders visual-humanoidmaze datasets only, not {name!r}")
    return name.removeprefix("visual-")


def source_paths(name: str, source: str | pathlib.Path | None) -> tuple[pathlib.Path, pathlib.Path]:
    """The source's train and -val files: ``source`` (and its ``-val.npz``), or the shipped sample of the state
    twin; ProbeError when one is missing."""
    train = pathlib.Path(source).expanduser() if source else datasets.SAMPLES_DIR / f"{state_name(name)}.npz"
    val = datasets.val_path_for(train)
    for path in (train, val):
        if not path.exists():
            raise ProbeError(f"source dataset {path} not found (--source PATH names a state dataset's .npz, "
                             "with its -val.npz beside it)")
        datasets.check_regular_file(path, "source dataset")
    return train, val


def changed_options(*, seed: int = 0, episodes: int | None = None, transitions: int | None = None,
                    episode_steps: int | None = None, source=None, **_unused) -> list[str]:
    """The options that make a rendering differ from the default (the whole shipped sample)."""
    out = [f"--episodes {episodes}, default: every source trajectory"] if episodes is not None else []
    return out + ([f"--source {source}, default: the shipped sample"] if source else [])


def _refuse_state_options(seed, transitions, episode_steps) -> None:
    given = [flag for flag, value, default in (("--seed", seed, 0), ("--transitions", transitions, None),
                                               ("--episode-steps", episode_steps, None)) if value != default]
    if given:
        verb = "does" if len(given) == 1 else "do"
        raise ProbeError(f"{', '.join(given)} {verb} not apply to a rendered dataset: its steps are the source's "
                         "(--source PATH, --episodes N for its first N trajectories)")


def _bounds(terminals: np.ndarray, limit: int | None) -> list[tuple[int, int]]:
    """(start, stop) rows of the source's trajectories, the first ``limit`` of them (all for None)."""
    starts, ends = datasets.trajectory_bounds(terminals)
    bounds = [(int(s), int(e) + 1) for s, e in zip(starts, ends)]
    return bounds[:limit] if limit is not None else bounds


def _read_source(path: pathlib.Path, family: str) -> dict:
    """The source's raw members, through every check training runs (a state file of ``family``)."""
    arrays = datasets.read_members(path, family)
    missing = [k for k in SOURCE_KEYS if k not in arrays]
    if missing:
        raise ProbeError(f"{path}: a rendering source needs {', '.join(SOURCE_KEYS)}; it has no {', '.join(missing)}")
    return arrays


def _plan(sources: dict, episodes: int | None) -> dict:
    """Per split, the source trajectories to render: the first ``episodes`` train ones and as many of the val
    ones in proportion (at least one)."""
    train = _bounds(sources["train"]["terminals"], None)
    val = _bounds(sources["val"]["terminals"], None)
    if episodes is not None and episodes > len(train):
        raise ProbeError(f"--episodes {episodes}: the source has {len(train)} train trajectories")
    if episodes is not None:
        val = val[:max(1, min(len(val), math.ceil(episodes * len(val) / len(train))))]
        train = train[:episodes]
    return {"train": [list(b) for b in train], "val": [list(b) for b in val]}  # lists: as params.json reads back


# --- the workers -------------------------------------------------------------------------


def _render_tasks(job: dict, tasks: list, on_steps) -> None:
    """Render the episodes ``tasks`` [(split, index)] of ``job`` in this process, skipping finished ones."""
    from probe.envs.rendering import gl_renderer, make_visual_env  # MuJoCo and GL only in the workers

    work = pathlib.Path(job["work"])
    env = make_visual_env(job["env_id"])
    renderer, u = gl_renderer(), env.unwrapped
    states = {}
    for split, index in tasks:
        path = episode_path(work, split, index)
        if path.exists():
            continue
        if split not in states:
            with np.load(job["source_paths"][split]) as z:
                states[split] = (z["qpos"], z["qvel"])
        start, stop = job["bounds"][split][index]
        qpos, qvel = states[split]
        t0, frames = time.time(), np.empty((stop - start, *FRAME_SHAPE), np.uint8)
        for t in range(stop - start):
            u.set_state(qpos[start + t], qvel[start + t])  # forward kinematics only: no physics step
            frames[t] = u.render()
            if (t + 1) % PROGRESS_EVERY == 0 or t + 1 == stop - start:
                on_steps((t + 1) - t // PROGRESS_EVERY * PROGRESS_EVERY)
        pio.write_npz_atomic(path, dict(observations=frames, gl_renderer=np.array(renderer),
                                        wall_time_s=np.float64(time.time() - t0)))
    env.close()


# --- the job -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class RenderOptions:
    """What :func:`generate` renders (``probe data generate visual-humanoidmaze-...``); None: the default. ``seed``,
    ``transitions`` and ``episode_steps`` are the state generators' and are refused unless at their defaults."""

    source: str | pathlib.Path | None = None  #: the state dataset rendered (None: the shipped sample)
    episodes: int | None = None  #: the source's first N trajectories, val in proportion (None: all)
    workers: int | None = None  #: worker processes; the bytes do not depend on it (None: 1)
    seed: int = 0  #: refused unless 0: a rendering has no randomness
    transitions: int | None = None  #: refused: the steps are the source's
    episode_steps: int | None = None  #: refused: the steps are the source's


def generate(name: str, out_dir: pathlib.Path, options: RenderOptions | None = None, *, progress: bool = True,
             **fields) -> list[pathlib.Path]:
    """Render ``<out_dir>/<name>.npz``, ``<name>-val.npz`` and ``<name>.meta.json`` from the source (module
    docstring), with ``options`` (:class:`RenderOptions`) or its fields as keywords, as
    :func:`probe.data.generate.run_generator` passes them (other keywords are ignored). Returns the written paths."""
    from probe.envs.rendering import gl_backend, make_visual_env

    known = {f.name for f in dataclasses.fields(RenderOptions)}
    options = options or RenderOptions(**{k: v for k, v in fields.items() if k in known})
    source, episodes, workers = options.source, options.episodes, options.workers
    _refuse_state_options(options.seed, options.transitions, options.episode_steps)
    workers = int(workers or 1)
    family = base_family(datasets.env_family(name))
    paths = source_paths(name, source)
    sources = {split: _read_source(path, family) for split, path in zip(("train", "val"), paths)}
    bounds = _plan(sources, episodes)
    env_id = datasets.env_name_for(name)
    make_visual_env(env_id).close()  # a missing GL backend is one line here, before anything is written
    params = dict(name=name, generator_version=GENERATOR_VERSION, env_id=env_id, bounds=bounds, episodes=episodes,
                  source_sha256={split: pio.sha256_file(path) for split, path in zip(("train", "val"), paths)})
    work = pathlib.Path(out_dir) / f"{name}.work"
    open_work(work, params)  # the source by its bytes, not its path: the same run resumes from another checkout
    job = dict(params, work=str(work), episode_steps=None,
               source_paths={split: str(path.resolve()) for split, path in zip(("train", "val"), paths)})
    plan = episode_plan(len(bounds["train"]), len(bounds["val"]))
    lengths = {(s, i): bounds[s][i][1] - bounds[s][i][0] for s, i in plan}
    t_start = time.time()
    run_pool(job, plan, _render_tasks, workers=workers, progress=progress, unit="frame", lengths=lengths)
    source_meta = datasets.read_metadata(datasets.metadata_path(paths[0])) or {}
    facts = dict(gl_backend=gl_backend(), wall_time_s=time.time() - t_start, workers=workers,
                 source_generator=source_meta.get("generator"),
                 command=f"probe data generate {name}" + (f" --source {source}" if source else "")
                 + (f" --episodes {episodes}" if episodes is not None else ""))
    facts["rendered_from"] = {split: dict(path=job["source_paths"][split], sha256=params["source_sha256"][split])
                              for split in ("train", "val")}
    return assemble(name, pathlib.Path(out_dir), work, params, sources, facts)


def assemble(name: str, out_dir: pathlib.Path, work: pathlib.Path, params: dict, sources: dict,
             facts: dict) -> list[pathlib.Path]:
    """Stack the rendered episodes with the source's rows into the train and -val files (uncompressed) and write
    the metadata."""
    import mujoco

    episodes = [(s, i) for s in ("train", "val") for i in range(len(params["bounds"][s]))]
    renderers = {str(_episode_field(work, s, i, "gl_renderer")) for s, i in episodes}
    if len(renderers) > 1:  # a run resumed on another machine: its frames are not one renderer's
        raise ProbeError(f"{work}: its episodes were rendered by {len(renderers)} renderers ({'; '.join(renderers)}); "
                         "delete it and render again on one machine")
    render_wall = sum(float(_episode_field(work, s, i, "wall_time_s")) for s, i in episodes)
    written, sha, counts = [], {}, {}
    for split, suffix in (("train", ""), ("val", "-val")):
        bounds = params["bounds"][split]
        rows = bounds[-1][1]  # the first trajectories: rows 0 .. the last one's stop
        members = {"observations": ((rows, *FRAME_SHAPE), np.uint8, _frames(work, split, len(bounds)))}
        for key in SOURCE_KEYS:
            arr = sources[split][key][:rows]
            members[key] = (arr.shape, arr.dtype, [arr])
        path = out_dir / f"{name}{suffix}.npz"
        write_stored_npz(path, members)
        written.append(path)
        sha[path.name] = pio.sha256_file(path)
        counts[split] = dict(episodes=len(bounds), transitions=rows)
    source_name = pathlib.Path(facts["rendered_from"]["train"]["path"]).name
    frames = sum(c["transitions"] for c in counts.values())
    meta = dict(
        generator=GENERATOR, generator_version=GENERATOR_VERSION, source="generated", name=name,
        env_id=params["env_id"],
        note=f"frames rendered by probe from {source_name} ({facts['source_generator'] or 'a user file'}), "
             "not OGBench's dataset",
        rendered_from=facts["rendered_from"], params=params, sha256=sha, counts=counts,
        transitions=counts["train"]["transitions"], mujoco_version=mujoco.__version__,
        gl_backend=facts["gl_backend"], gl_renderer=renderers.pop(), libm=LIBM, workers=facts["workers"],
        wall_time_s=round(facts["wall_time_s"], 1),
        render_ms_per_frame=round(1000 * render_wall / max(1, frames), 2), command=facts["command"],
    )
    meta_path = out_dir / f"{name}.meta.json"
    pio.write_json_atomic(meta_path, meta)
    return written + [meta_path]


def _frames(work: pathlib.Path, split: str, count: int):
    """The rendered frames of ``split``'s episodes in order, one episode in memory at a time."""
    for index in range(count):
        yield _episode_field(work, split, index, "observations")


def _episode_field(work: pathlib.Path, split: str, index: int, key: str) -> np.ndarray:
    """One member of a finished episode's file."""
    with np.load(episode_path(work, split, index)) as z:
        return z[key]
