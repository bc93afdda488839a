"""Centred humanoid replays of k-step segments (rerun, viser, mp4), and the segment helpers
that ``probe replay`` and ``probe neighbours`` share.

:func:`replay_segment` is ``probe replay``'s entry point: one segment, centred at its start,
written as ``replay.rrd``, ``.viser``/``.html`` and ``.mp4`` under
``<out>/<dataset>/replay/index-<T>/``.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from probe.analysis.neighbours import labels as labelling
from probe.analysis.neighbours.labels import LABELS
from probe.analysis.neighbours.search import window_facts
from probe.config import defaults as config
from probe.config.limits import in_range
from probe.core import io as pio
from probe.core.errors import ProbeError
from probe.core.runtime import Runtime
from probe.data import datasets
from probe.data.observations import is_image_array
from probe.envs.ids import make_env
from viz.outputs import prune_outputs

DEFAULT_ENV = "humanoidmaze-medium-v0"  # the env whose model replays a dataset of no humanoidmaze env


def load_humanoid_dataset(env: str = "humanoidmaze", dataset: str | Path | None = None
                          ) -> tuple[datasets.DatasetRef, dict, str]:
    """Resolve and load the dataset of ``env``/``dataset``; check it has humanoid qpos.
    Returns (reference, arrays, sha256 of the train file)."""
    ref = datasets.resolve_dataset(env, dataset)
    data = datasets.load_dataset(ref.train_path)
    if "qpos" not in data or data["qpos"].shape[1] != 28:
        shape = None if "qpos" not in data else data["qpos"].shape
        raise ProbeError(f"{ref.train_path}: replays need humanoid qpos (T, 28), got {shape}")
    return ref, data, pio.sha256_file(ref.train_path)


def parse_reference(text: str, what: str = "--reference") -> tuple[str, int | None]:
    """``index:T`` -> ("index", T); a behaviour name -> (name, None). ``what`` names the argument in errors."""
    if text.startswith("index:"):
        try:
            t = int(text.split(":", 1)[1])
        except ValueError:
            raise ProbeError(f"{what} index:T needs an integer T, got {text!r}") from None
        return "index", t
    if text not in LABELS:
        raise ProbeError(f"unknown reference {text!r}: use one of {', '.join(LABELS)} or index:T")
    return text, None


def row_of_index(index, t: int) -> int:
    """Row of the segment that starts at dataset index t (ProbeError when none does)."""
    n = len(index.end_of)
    if not 0 <= t < n:
        raise ProbeError(f"index:{t} is outside the dataset (0..{n - 1})")
    row = int(np.searchsorted(index.starts, t))
    if row >= len(index.starts) or index.starts[row] != t:
        raise ProbeError(f"index:{t} is the last state of its trajectory: no segment starts there")
    return row


def where(data: dict, t: int) -> dict:
    """Where dataset index t lies: trajectory number, step in it, start (x, y)."""
    starts, _ = datasets.dataset_bounds(data)
    traj = int(np.searchsorted(starts, t, side="right") - 1)
    xy = data["qpos"][t, :2]
    return {"dataset_index": int(t), "trajectory": traj, "step_in_trajectory": int(t - starts[traj]),
            "start_xy": [round(float(xy[0]), 3), round(float(xy[1]), 3)]}


def centre_qpos(qpos: np.ndarray) -> np.ndarray:
    """A copy of a (T, nq) qpos window with the root's (x, y) shifted so the first state sits at
    (0, 0); heights, orientation and joints are unchanged."""
    out = np.array(qpos, dtype=np.float64, copy=True)
    out[:, :2] -= out[0, :2]
    return out


def segment_qpos(qpos: np.ndarray, start: int, goal: int) -> np.ndarray:
    """Centred qpos of a segment's states ``start .. goal`` (inclusive)."""
    return centre_qpos(qpos[start:goal + 1])


def window_qpos(data: dict, index, t: int, k: int) -> np.ndarray:
    """Centred qpos of the k-step segment at t (states t .. min(t + k, trajectory end))."""
    return segment_qpos(data["qpos"], int(t), int(min(t + k, index.end_of[t])))


def has_images(data: dict) -> bool:
    """Whether a dataset's observations are image frames (a visual dataset's uint8 [N, H, W, C])."""
    return is_image_array(data["observations"])


def window_frames(data: dict, index, t: int, k: int) -> np.ndarray | None:
    """The images of the k-step segment at t, one per state its replay shows (:func:`window_qpos`): uint8
    (states, H, W, C) rows of a visual dataset's observations (read from a memory map as they are needed);
    None for a state dataset."""
    if not has_images(data):
        return None
    return np.array(data["observations"][int(t):int(min(t + k, index.end_of[t])) + 1], np.uint8)


def humanoid_env_for(dataset_name: str) -> str:
    """OGBench env id whose model replays a dataset (its own humanoidmaze env, that of its state twin for a visual
    dataset, else the default)."""
    name = dataset_name.removeprefix(config.VISUAL_PREFIX)
    if datasets.env_family(name) == "humanoidmaze" and name.endswith("-v0") and name.count("-") >= 3:
        return datasets.env_name_for(name)
    return DEFAULT_ENV


@functools.lru_cache(maxsize=4)
def replay_env(env_name: str = DEFAULT_ENV) -> tuple:
    """The MuJoCo model of an OGBench humanoid env (``env.unwrapped.model``) and the seconds
    between two dataset steps (MuJoCo timestep x frame skip): what the viewers draw with."""
    env = make_env(env_name)
    model, dt = env.unwrapped.model, float(env.unwrapped.dt)
    env.close()
    return model, dt


def serve_groups(groups: list[dict], env_name: str, port: int, seconds: float | None = None, log=print) -> None:
    """Serve replay groups live with viser on 127.0.0.1:``port`` (until Ctrl-C, or ``seconds``); ``log`` gets the
    address served on. A taken port is a ProbeError."""
    # MuJoCo, rerun, viser and torch only when replays are made: NeighbourOptions imports this module
    from viz.viser_scene import serve_scene

    model, dt = replay_env(env_name)
    serve_scene(groups, dt, model=model, port=port, seconds=seconds, log=log)


REPLAY_SUFFIXES = (".rrd", ".viser", ".html", ".mp4", ".png")  # what write_replays may write, per stem


@dataclass(frozen=True)
class Scene:
    """What a replay shows: the humanoids of every group, the mp4's rows, the env that replays them and the text."""

    groups: list[dict]  #: one per method: the reference, then its neighbours, each centred at its own start
    video_rows: list[list[dict]] | None  #: the mp4's rows of captioned humanoids (None: no mp4 and no png)
    env_name: str  #: the env whose MuJoCo model replays the qpos
    summary: str | None = None  #: markdown shown beside the replays in the recording
    title: str | None = None  #: drawn above the mp4's grid (so also on the png): the dataset's name, source and size


def write_replays(out_dir: Path, stem: str, scene: Scene, timings: dict, fps: float | None = None,
                  progress: bool = False) -> dict:
    """Write ``<stem>.rrd``, ``.viser``, ``.html`` and (unless the ``scene`` has no video rows) ``.mp4``
    plus a PNG of its middle frame; fills ``timings`` (seconds per output). The scene's ``title`` is drawn above
    the mp4's grid, so also on the PNG.

    ``fps`` None plays the mp4 in real time (one frame per dataset step, 1 / dt). Files of
    ``stem`` an earlier run wrote and this one does not (the mp4 and png under ``--no-video``)
    are removed, so the directory only holds what the new json lists."""
    # MuJoCo, rerun, viser and torch only when replays are made: NeighbourOptions imports this module
    from viz import render, rerun_humanoid, viser_scene

    groups, video_rows = scene.groups, scene.video_rows
    model, dt = replay_env(scene.env_name)
    written = {}
    t0 = time.perf_counter()
    written["rrd"] = rerun_humanoid.write_rrd(out_dir / f"{stem}.rrd", groups, dt, model, summary=scene.summary,
                                              progress=progress)
    timings["rrd_s"] = round(time.perf_counter() - t0, 2)
    t0 = time.perf_counter()
    written["viser"] = viser_scene.write_viser(out_dir / f"{stem}.viser", out_dir / f"{stem}.html", groups, dt,
                                               model, progress=progress)
    written["html"] = {"path": str(out_dir / f"{stem}.html")}
    timings["viser_s"] = round(time.perf_counter() - t0, 2)
    if video_rows is not None:
        t0 = time.perf_counter()
        T = max(len(c["qpos"]) for row in video_rows for c in row)
        written["mp4"] = render.write_mp4(out_dir / f"{stem}.mp4", video_rows, fps=fps or 1.0 / dt, png_frame=T // 2,
                                          png_path=out_dir / f"{stem}.png", progress=progress, title=scene.title)
        written["png"] = {"path": str(out_dir / f"{stem}.png"), "frame": T // 2}
        timings["mp4_s"] = round(time.perf_counter() - t0, 2)
    prune_outputs(out_dir, [f"{stem}{s}" for s in REPLAY_SUFFIXES], [Path(v["path"]).name for v in written.values()])
    return written


def neighbour_groups(results: dict, ks: dict[str, int], data: dict, index, t_ref: int, ref_labels: list[str],
                     loc: dict, video_neighbours: int) -> tuple[list[dict], list[list[dict]]]:
    """Replay groups (one per method: the reference, then its neighbours, each centred at its
    own start over the method's own k) and the video rows (the reference and the first
    ``video_neighbours`` neighbours, captioned) of ``probe neighbours``' results. On a visual dataset each
    humanoid and video cell carries its segment's images as ``frames`` (:func:`window_frames`), which the
    recording and the mp4 show beside it."""
    # MuJoCo, rerun, viser and torch only when replays are made: NeighbourOptions imports this module
    from viz.rerun_humanoid import REFERENCE_COLOR, neighbour_color

    groups, video_rows = [], []
    for m, res in results.items():
        humans = [dict(slot="reference", qpos=window_qpos(data, index, t_ref, ks[m]), color=REFERENCE_COLOR,
                       frames=window_frames(data, index, t_ref, ks[m]),
                       info=dict(role="reference", dataset_index=t_ref, labels=ref_labels, start_xy=loc["start_xy"],
                                 **window_facts(index, t_ref, ks[m])))]
        for n in res["neighbours"]:
            humans.append(dict(slot=f"n{n['rank']:02d}", qpos=window_qpos(data, index, n["dataset_index"], ks[m]),
                               color=neighbour_color(n["rank"] - 1),
                               frames=window_frames(data, index, n["dataset_index"], ks[m]),
                               info=dict(role="neighbour", rank=n["rank"], dataset_index=n["dataset_index"],
                                         similarity=n["similarity"], labels=n["labels"], start_xy=n["start_xy"],
                                         **window_facts(index, n["dataset_index"], ks[m]))))
        groups.append(dict(name=m, title=m, humanoids=humans))
        video_rows.append([dict(qpos=h["qpos"], color=h["color"], caption=caption(m, h["info"]), frames=h["frames"])
                           for h in humans[:1 + video_neighbours]])
    return groups, video_rows


def caption(method: str, info: dict) -> str:
    """Caption of one replay: method and reference index, or rank, index and similarity; its
    labels (``no label`` for none); and ``truncated: n of k + 1 states`` when its window runs past its
    trajectory's end."""
    head = (f"{method} reference {info['dataset_index']}" if info.get("role") == "reference" else
            f"#{info['rank']} idx {info['dataset_index']} sim {info['similarity']:.3f}")
    lines = [head, ",".join(info.get("labels") or []) or "no label"]  # as the rerun grid's cells say it
    if info.get("truncated"):
        lines.append(f"truncated: {info['states']} of {info['of']} states")
    return "\n".join(lines)


def replay_segment(segment: str, env: str = "humanoidmaze", dataset: str | Path | None = None, k: int | None = None,
                   out: str | Path = "runs", video: bool = True, fps: float | None = None,
                   runtime: Runtime | None = None) -> dict:
    """Replay the segment ``index:T`` (k steps; default the env family's k), centred at its start;
    ``fps`` None plays the mp4 in real time; ``runtime``: its progress bars (default: none).

    Returns ``{"dataset" (name, source, steps, path), "t", "k", "where", "labels", "scores",
    "states", "truncated", "written" (output name -> facts with ``path``), "timings_s"}``.
    """
    # MuJoCo, rerun, viser and torch only when replays are made: NeighbourOptions imports this module
    from probe.data.segments import SegmentIndex
    from viz import rerun_humanoid

    if fps is not None:
        in_range("fps", fps, "--fps")
    reference, t = parse_reference(segment, "the segment")
    if reference != "index":
        raise ProbeError(f"replay takes index:T, got {segment!r} (named behaviours: use probe neighbours)")
    ref, data, _ = load_humanoid_dataset(env, dataset)
    family = datasets.env_family(ref.name)
    k = k or config.config_for(family if family in config.FAMILIES else "humanoidmaze")["k"]
    if k < 1:
        raise ProbeError(f"--k must be at least 1, got {k}")
    index = SegmentIndex(data, k, 1)
    row = row_of_index(index, t)
    loc = where(data, t)
    starts = index.starts[row:row + 1]
    seg = labelling.label_windows(labelling.step_features(data["qpos"], data["qvel"], index.end_of),
                                  starts, index.goal_indices(starts, k), k)
    labs = seg.names_at(0)
    qpos = window_qpos(data, index, t, k)
    frames = window_frames(data, index, t, k)  # a visual dataset's images of the segment, shown beside the body
    facts = window_facts(index, t, k)
    info = dict(role="reference", dataset_index=t, labels=labs, start_xy=loc["start_xy"], **facts)
    groups = [dict(name="segment", title=f"index:{t}", humanoids=[dict(
        slot="reference", qpos=qpos, color=rerun_humanoid.REFERENCE_COLOR, info=info, frames=frames)])]
    rows = [[dict(qpos=qpos, color=rerun_humanoid.REFERENCE_COLOR, caption=caption("segment", info), frames=frames)]]
    timings: dict = {}
    t0 = time.perf_counter()
    title = f"{ref.name} ({ref.source}), {len(data['observations'])} steps, {ref.train_path}"
    scene = Scene(groups, rows if video else None, humanoid_env_for(ref.name), None, title)
    written = write_replays(Path(out) / ref.name / "replay" / f"index-{t}", "replay", scene, timings, fps=fps,
                            progress=bool(runtime and runtime.progress))
    timings["total_s"] = round(time.perf_counter() - t0, 2)
    return {"dataset": dict(name=ref.name, source=ref.source, steps=int(len(data["observations"])),
                            path=str(ref.train_path)),
            "t": t, "k": k, "where": loc, "labels": labs, "scores": seg.scores_at(0), "states": len(qpos),
            "truncated": facts["truncated"], "written": written, "timings_s": timings}
