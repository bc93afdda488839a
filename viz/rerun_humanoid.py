"""Humanoid replays as rerun recordings (DESIGN §6 "Replay", §7).

Geometry poses come from MuJoCo's kinematics (``mj_kinematics``) on the env's own model
for each qpos. Shapes are logged once (static); poses per frame with ``send_columns`` on
the ``frame`` (sequence) and ``time`` (seconds) timelines.

A *group* is one method: ``{"name": "carl", "title": "CARL", "humanoids":
[{"slot": "reference", "qpos": (T, nq), "color": (r, g, b), "info": {...}}, ...]}``, the
reference first, every replay centred at its own start. Each group is drawn twice:

* ``/<group>/overlay``: the paper's figure, the reference and its top three neighbours
  (grey, blue, yellow, red) sharing the reference's start;
* ``/<group>/grid``: every humanoid in its own square cell (:func:`grid_cells`: wide enough
  that no root leaves its cell), with a text label (rank, similarity, labels, truncation),
  one tab per method.

Entities: ``/<group>/<view>/<slot>`` (per-humanoid data as AnyValues; in the grid also its
cell's Transform3D), ``.../capsules`` (Capsules3D), ``.../spheres`` (Ellipsoids3D),
``/<group>/grid/<slot>/label`` (a labelled point), ``/<group>/<view>/floor`` and a
``/summary`` text document. The blueprint opens on the overlays, with the grids one tab away.

rerun capsules run from their origin along +z; MuJoCo's are centred on the geom frame, so
each capsule's translation is the geom position minus half its length along its z axis.
rerun quaternions are xyzw, MuJoCo's wxyz.
"""

from __future__ import annotations

import functools
from pathlib import Path

import mujoco
import numpy as np

from probe.errors import ProbeError
from viz.rrd_file import atomic_recording

DEFAULT_ENV = "humanoidmaze-medium-v0"
REFERENCE_COLOR = (115, 115, 115)  # grey; MuJoCo lighting brightens it
# Top three as in the paper's figure (blue, yellow, red), then distinct hues.
TOP_COLORS = [(31, 119, 180), (235, 190, 30), (214, 39, 40)]
FLOOR_HALF = 2.5  # m, half width of the floor tile drawn under each view
OVERLAY_HUMANOIDS = 4  # the paper's figure: the reference and its top three neighbours
BODY_REACH = 0.9  # m a limb can reach from the root in the plane (a fallen humanoid lies ~1.6 m long)
CELL_GAP = 0.3  # m of floor between two cells' reach


def neighbour_color(rank: int) -> tuple[int, int, int]:
    """Colour of the neighbour of 0-based ``rank``: blue, yellow, red, then golden-ratio hues."""
    if rank < len(TOP_COLORS):
        return TOP_COLORS[rank]
    import colorsys

    h = (0.12 + 0.618034 * rank) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.65, 0.9)
    return int(r * 255), int(g * 255), int(b * 255)


@functools.lru_cache(maxsize=4)
def env_model(env_name: str = DEFAULT_ENV) -> mujoco.MjModel:
    """The MuJoCo model of an OGBench humanoid env (``env.unwrapped.model``)."""
    from probe.envs import make_env

    env = make_env(env_name)
    model = env.unwrapped.model
    env.close()
    return model


@functools.lru_cache(maxsize=4)
def env_dt(env_name: str = DEFAULT_ENV) -> float:
    """Seconds between two dataset steps of an env (MuJoCo timestep x frame skip)."""
    from probe.envs import make_env

    env = make_env(env_name)
    dt = float(env.unwrapped.dt)
    env.close()
    return dt


def humanoid_env_for(dataset_name: str) -> str:
    """OGBench env id whose model replays a dataset (its own humanoidmaze env, else the default)."""
    from probe.datasets import env_family, env_name_for

    if env_family(dataset_name) == "humanoidmaze" and dataset_name.endswith("-v0") and dataset_name.count("-") >= 3:
        return env_name_for(dataset_name)
    return DEFAULT_ENV


def grid_cells(humanoids: list[dict]) -> tuple[float, np.ndarray]:
    """Cell width and (n, 3) cell centres of a grid holding every humanoid in its own cell.

    Each replay is centred at its own start, so its root stays within ``reach`` (the largest
    |x| or |y| of any root over any frame) of its cell's centre; a cell of width
    ``2 (reach + BODY_REACH) + CELL_GAP`` keeps every body inside its own cell. Cells run in
    rows of ceil(sqrt(2 n)) (a grid twice as wide as tall fits a viewer's window), left to
    right, top to bottom (rank order)."""
    n = len(humanoids)
    reach = max(float(np.abs(np.asarray(h["qpos"])[:, :2]).max()) for h in humanoids) if n else 0.0
    cell = 2 * (reach + BODY_REACH) + CELL_GAP
    cols = max(1, int(np.ceil(np.sqrt(2 * n))))
    i = np.arange(n)
    centres = np.stack([(i % cols) * cell, -(i // cols) * cell, np.zeros(n)], axis=1)
    return float(cell), centres


def grid_label(info: dict | None) -> str:
    """The one-line text shown in a humanoid's grid cell, short so that neighbouring cells'
    labels do not overlap: ``#rank sim labels`` (or ``reference labels``; ``-`` for no label),
    then ``TRUNCATED n/k+1`` when its window runs past its trajectory's end. The dataset index
    and the rest are in the entity's hover data."""
    info = info or {}
    head = f"#{info['rank']} {info['similarity']:.2f}" if info.get("role") == "neighbour" else "reference"
    labels = ",".join(info.get("labels") or []) or "-"
    tail = f" TRUNCATED {info['states']}/{info['of']}" if info.get("truncated") else ""
    return f"{head} {labels}{tail}"


class HumanoidKinematics:
    """Geom poses of the humanoid (every geom on a non-world body) for qpos sequences."""

    def __init__(self, env_name: str = DEFAULT_ENV, model: mujoco.MjModel | None = None):
        self.model = model if model is not None else env_model(env_name)
        m = self.model
        self.data = mujoco.MjData(m)
        self.geoms = np.flatnonzero(m.geom_bodyid > 0)
        types = m.geom_type[self.geoms].astype(int)
        capsule, sphere = int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE)
        bad = [int(t) for t in types if t not in (capsule, sphere)]
        if bad:
            raise ProbeError(f"humanoid geoms of unsupported types {sorted(set(bad))} (only capsules and spheres)")
        self.is_capsule = types == capsule
        self.radius = m.geom_size[self.geoms, 0].astype(np.float64)
        self.half_length = np.where(self.is_capsule, m.geom_size[self.geoms, 1], 0.0)
        self.names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom{g}" for g in self.geoms]

    def poses(self, qpos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(T, G, 3) world positions and (T, G, 4) wxyz quaternions of the humanoid geoms."""
        qpos = np.asarray(qpos, np.float64)
        if qpos.ndim != 2 or qpos.shape[1] != self.model.nq:
            raise ProbeError(f"qpos must be (T, {self.model.nq}), got {qpos.shape}")
        d = self.data
        pos = np.empty((len(qpos), len(self.geoms), 3))
        quat = np.empty((len(qpos), len(self.geoms), 4))
        for t in range(len(qpos)):
            d.qpos[:] = qpos[t]
            mujoco.mj_kinematics(self.model, d)
            pos[t] = d.geom_xpos[self.geoms]
            for j, g in enumerate(self.geoms):
                mujoco.mju_mat2Quat(quat[t, j], d.geom_xmat[g])
        return pos, quat


def wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    """MuJoCo (w, x, y, z) quaternions to rerun's (x, y, z, w)."""
    q = np.asarray(q)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def quat_z_axis(q_wxyz: np.ndarray) -> np.ndarray:
    """The body z axis (third column of the rotation) of wxyz quaternions, (..., 3)."""
    w, x, y, z = (q_wxyz[..., i] for i in range(4))
    return np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def capsule_origins(pos: np.ndarray, quat_wxyz: np.ndarray, half_length: np.ndarray) -> np.ndarray:
    """rerun capsule translations: MuJoCo's geom centre minus half the length along its z axis."""
    return pos - quat_z_axis(quat_wxyz) * np.asarray(half_length)[..., None]


def _rgba(color, n: int) -> np.ndarray:
    c = np.asarray(color, np.uint8).reshape(-1)
    if len(c) == 3:
        c = np.concatenate([c, [255]]).astype(np.uint8)
    return np.tile(c, (n, 1))


def _any_value(v):
    if isinstance(v, (list, tuple)) and all(isinstance(x, str) for x in v):
        return ", ".join(v) if v else "none"
    if isinstance(v, (list, tuple)):
        return np.asarray(v, np.float64)
    return v


def log_humanoid(rec, path: str, kin: HumanoidKinematics, qpos: np.ndarray, color, dt: float,
                 info: dict | None = None) -> int:
    """Log one humanoid at entity ``path``: static shapes, per-frame poses; returns frames."""
    import rerun as rr

    pos, quat = kin.poses(qpos)
    T = len(qpos)
    cap, sph = kin.is_capsule, ~kin.is_capsule
    if info:
        rec.log(path, rr.AnyValues(**{k: _any_value(v) for k, v in info.items()}), static=True)
    frames = rr.TimeColumn("frame", sequence=np.arange(T))
    seconds = rr.TimeColumn("time", duration=np.arange(T) * dt)
    if cap.any():
        rec.log(f"{path}/capsules", rr.Capsules3D(lengths=2 * kin.half_length[cap], radii=kin.radius[cap],
                                                  colors=_rgba(color, int(cap.sum())),
                                                  fill_mode=rr.components.FillMode.Solid), static=True)
        tr = capsule_origins(pos[:, cap], quat[:, cap], kin.half_length[cap]).astype(np.float32)
        q = wxyz_to_xyzw(quat[:, cap]).astype(np.float32)
        n = int(cap.sum())
        rec.send_columns(f"{path}/capsules", indexes=[frames, seconds],
                         columns=rr.Capsules3D.columns(translations=tr.reshape(-1, 3),
                                                       quaternions=q.reshape(-1, 4)).partition([n] * T))
    if sph.any():
        r = kin.radius[sph]
        rec.log(f"{path}/spheres", rr.Ellipsoids3D(half_sizes=np.repeat(r[:, None], 3, axis=1),
                                                   colors=_rgba(color, int(sph.sum())),
                                                   fill_mode=rr.components.FillMode.Solid), static=True)
        n = int(sph.sum())
        rec.send_columns(f"{path}/spheres", indexes=[frames, seconds],
                         columns=rr.Ellipsoids3D.columns(centers=pos[:, sph].astype(np.float32).reshape(-1, 3))
                         .partition([n] * T))
    return T


def write_rrd(path: str | Path, groups: list[dict], dt: float, *, summary: str | None = None,
              env_name: str = DEFAULT_ENV, app_id: str = "probe-neighbours", progress: bool = False,
              active_tab: int = 0) -> dict:
    """Write a rerun recording of humanoid groups to ``path``: per group an overlay view (the
    reference and its top three) and a grid view (every humanoid in its own cell), as two tabs
    of the blueprint (``active_tab`` 0, the overlays, opens). ``progress`` shows a bar over the
    humanoids logged.

    Returns facts: entity paths of the humanoids, frames (the longest replay), cell width per group."""
    path = Path(path)
    kin = HumanoidKinematics(env_name)
    with atomic_recording(path, app_id, recording_id=f"{app_id}-{path.parent.name}") as rec:
        facts = _log_groups(rec, groups, kin, dt, summary, progress, active_tab)
    return dict(path=str(path), **facts)


def _floor(rec, path: str, centre, half: float) -> None:
    import rerun as rr

    rec.log(path, rr.Boxes3D(centers=[[centre[0], centre[1], -0.005]], half_sizes=[[half, half, 0.005]],
                             colors=[[60, 66, 80, 255]], fill_mode=rr.components.FillMode.Solid), static=True)


def replay_blueprint(groups: list[dict], summary: bool, dt: float, active_tab: int = 0):
    """The blueprint of a replay recording: per group an overlay view (the reference and its top
    three), and, for groups of more than one humanoid, a grid view; the overlays share the
    first tab (open), each grid has a tab of its own, the summary text below; the frame timeline plays in real time
    (1 / dt frames per second), looping. ``active_tab`` picks the tab that opens (0: the
    overlays; 1: the first method's grid)."""
    import rerun.blueprint as rrb

    overlays, grids = [], []
    for group in groups:
        g, hs = group["name"], group["humanoids"]
        title = group.get("title", g)
        if len(hs) < 2:  # a single replay (probe replay): the overlay is all there is
            overlays.append(rrb.Spatial3DView(origin=f"/{g}/overlay", name=title))
            continue
        overlays.append(rrb.Spatial3DView(origin=f"/{g}/overlay",
                                          name=f"{title}: reference + top {min(OVERLAY_HUMANOIDS, len(hs)) - 1} "
                                               "(grey; blue, yellow, red)",
                                          eye_controls=rrb.archetypes.EyeControls3D(
                                              position=(4.5, -4.5, 3.0), look_target=(0.0, 0.0, 0.7), eye_up=(0, 0, 1))))
        cell, centres = grid_cells(hs)
        mid = (centres.min(axis=0) + centres.max(axis=0)) / 2
        extent = float(np.ptp(centres[:, :2], axis=0).max()) + cell
        grids.append(rrb.Spatial3DView(origin=f"/{g}/grid", name=f"grid: {title}, all {len(hs) - 1} neighbours",
                                       eye_controls=rrb.archetypes.EyeControls3D(
                                           position=tuple(mid + [0.0, -0.25 * extent, 0.75 * extent]),
                                           look_target=tuple(mid), eye_up=(0, 0, 1))))
    layout = rrb.Horizontal(*overlays, name="overlay (paper figure)")
    if grids:  # one tab per method's grid: a whole window for its cells
        layout = rrb.Tabs(layout, *grids, active_tab=active_tab, name="views")
    if summary:
        layout = rrb.Vertical(layout, rrb.TextDocumentView(origin="/summary", name="summary"), row_shares=[4, 1])
    return rrb.Blueprint(layout, rrb.TimePanel(state="expanded", timeline="frame", play_state="playing", loop_mode="all",
                                               fps=1.0 / dt),
                         rrb.SelectionPanel(state="collapsed"))


def _log_groups(rec, groups: list[dict], kin: HumanoidKinematics, dt: float, summary: str | None,
                progress: bool = False, active_tab: int = 0) -> dict:
    import rerun as rr
    from tqdm import tqdm

    # the blueprint first: a viewer opens on the layout at once, while the data streams in
    rec.send_blueprint(replay_blueprint(groups, bool(summary), dt, active_tab))
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if summary:
        rec.log("/summary", rr.TextDocument(summary, media_type=rr.MediaType.MARKDOWN), static=True)
    entities, frames, cells = [], 0, {}
    total = sum(min(OVERLAY_HUMANOIDS, len(g["humanoids"])) + len(g["humanoids"]) * (len(g["humanoids"]) > 1)
                for g in groups)
    bar = tqdm(total=total, desc="rrd", unit="humanoid", disable=not progress, leave=False)
    for group in groups:  # every overlay first: the view a viewer opens on fills in first
        g, hs = group["name"], group["humanoids"]
        _floor(rec, f"/{g}/overlay/floor", (0.0, 0.0), FLOOR_HALF)
        for h in hs[:OVERLAY_HUMANOIDS]:
            ent = f"/{g}/overlay/{h['slot']}"
            frames = max(frames, log_humanoid(rec, ent, kin, h["qpos"], h["color"], dt, h.get("info")))
            entities.append(ent)
            bar.update()
    for group in groups:
        g, hs = group["name"], group["humanoids"]
        if len(hs) < 2:
            continue
        cell, centres = grid_cells(hs)
        cells[g] = cell
        lo, hi = centres.min(axis=0), centres.max(axis=0)
        _floor(rec, f"/{g}/grid/floor", (lo + hi)[:2] / 2, float((hi - lo)[:2].max()) / 2 + cell / 2)
        for h, c in zip(hs, centres):
            ent = f"/{g}/grid/{h['slot']}"
            rec.log(ent, rr.Transform3D(translation=c), static=True)
            rec.log(f"{ent}/cell", rr.LineStrips3D([[[x * cell / 2, y * cell / 2, 0.01] for x, y in
                                                    ((-1, -1), (1, -1), (1, 1), (-1, 1), (-1, -1))]],
                                                  colors=[[150, 150, 160, 255]], radii=0.01), static=True)
            rec.log(f"{ent}/label", rr.Points3D([[-cell / 2 + 0.1, cell / 2 - 0.1, 0.05]], radii=0.04,
                                                colors=[h["color"]], labels=[grid_label(h.get("info"))],
                                                show_labels=True), static=True)
            frames = max(frames, log_humanoid(rec, ent, kin, h["qpos"], h["color"], dt, h.get("info")))
            entities.append(ent)
            bar.update()
    bar.close()
    return {"entities": entities, "frames": int(frames), "cell_m": cells}
