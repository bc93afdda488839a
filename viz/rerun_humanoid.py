"""Humanoid replays as rerun recordings.

Geometry poses come from MuJoCo's kinematics (``mj_kinematics``) on the env's own model
for each qpos; the caller builds that model (and the env's dt) and passes them in. Shapes
are logged once (static); poses per frame with ``send_columns`` on
the ``frame`` (sequence) and ``time`` (seconds) timelines.

A *group* is one method: ``{"name": "carl", "title": "CARL", "humanoids":
[{"slot": "reference", "qpos": (T, nq), "color": (r, g, b), "info": {...}}, ...]}``, the
reference first, every replay centred at its own start. Each group is drawn twice:

* ``/<group>/overlay``: the paper's figure, the reference and its top three neighbours
  (grey, blue, yellow, red) sharing the reference's start;
* ``/<group>/grid``: every humanoid in its own cell (:func:`grid_cells`: a square wide enough
  that no root leaves it, each replay centred on its path by :func:`grid_shift`, under a band
  holding its text, one label per line (rank, similarity, labels, truncation:
  :func:`cell_label_lines`), one tab per method.

Entities: ``/<group>/<view>/<slot>`` (per-humanoid data as AnyValues; in the grid also its
cell's Transform3D), ``.../capsules`` (Capsules3D), ``.../spheres`` (Ellipsoids3D),
``/<group>/grid/<slot>/label`` (a labelled point), ``/<group>/<view>/floor``, a
``/summary`` text document and, for a visual dataset, ``/<group>/frames/<slot>/image``: the frames of each
segment (:mod:`viz.rerun_frames`). The blueprint opens on the overlays, with the grids one tab away.

rerun capsules run from their origin along +z; MuJoCo's are centred on the geom frame, so
each capsule's translation is the geom position minus half its length along its z axis.
rerun quaternions are xyzw, MuJoCo's wxyz.
"""

from __future__ import annotations

import colorsys
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from probe.core.errors import ProbeError
from viz.figures import fixed
from viz.rrd_file import atomic_recording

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

    h = (0.12 + 0.618034 * rank) % 1.0
    r, g, b = colorsys.hsv_to_rgb(h, 0.65, 0.9)
    return int(r * 255), int(g * 255), int(b * 255)


# rerun 0.41 draws a 3-D label as its point's colour on a translucent dark box: (52, 55, 62) over the
# grid's floor in the default (dark) theme, measured on a headless screenshot (viz.rerun_shot)
LABEL_BACKGROUND = (52, 55, 62)
LABEL_CONTRAST = 4.5  # WCAG 2's minimum contrast ratio for normal text (level AA)


def relative_luminance(rgb) -> float:
    """WCAG 2 relative luminance of an sRGB colour (0-255 channels): 0 black .. 1 white."""
    c = np.asarray(rgb, np.float64)[:3] / 255.0
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    return float(lin @ [0.2126, 0.7152, 0.0722])


def contrast_ratio(a, b) -> float:
    """WCAG 2 contrast ratio of two colours, 1 (same) .. 21 (black on white)."""
    la, lb = sorted((relative_luminance(a), relative_luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


def label_color(rgb, background=LABEL_BACKGROUND, ratio: float = LABEL_CONTRAST) -> tuple[int, int, int]:
    """The colour a humanoid's label is drawn in: its own colour mixed towards white, by the least
    share (in 1 % steps) that gives at least ``ratio`` contrast against the label ``background``,
    so the label keeps its humanoid's hue and stays readable (the humanoid keeps its own colour)."""
    c = np.asarray(rgb, np.float64)[:3]
    for t in np.linspace(0.0, 1.0, 101):
        out = tuple(int(round(v)) for v in c + t * (255.0 - c))
        if contrast_ratio(out, background) >= ratio:
            return out
    return (255, 255, 255)


def grid_shift(qpos: np.ndarray) -> np.ndarray:
    """(3,) shift that centres a replay in its grid cell: minus the middle of its root's (x, y)
    bounding box over the window (z 0). A walker is then drawn about the middle of its path,
    not its start, so a cell needs only half the path's length on each side."""
    xy = np.asarray(qpos)[:, :2]
    return np.r_[-(xy.min(axis=0) + xy.max(axis=0)) / 2, 0.0]


def grid_cells(humanoids: list[dict]) -> tuple[float, np.ndarray]:
    """Cell width and (n, 3) centres of a grid holding every humanoid in its own cell.

    In the grid each replay is shifted by :func:`grid_shift`, so its root stays within
    ``reach`` (half the largest side of any root's bounding box) of its centre; a square of
    width ``cell = 2 (reach + BODY_REACH) + CELL_GAP`` keeps every body inside its own cell.
    Above each square is its label band (:func:`label_band`), so rows are ``cell (1 + band)``
    apart and columns ``cell``; the column count is the one that draws cells largest in a
    ``GRID_VIEW_ASPECT`` view. Left to right, top to bottom (rank order)."""
    n = len(humanoids)
    reach = max(float(np.ptp(np.asarray(h["qpos"])[:, :2], axis=0).max()) / 2 for h in humanoids) if n else 0.0
    cell = 2 * (reach + BODY_REACH) + CELL_GAP
    cols = grid_columns(n, 1 + label_band(humanoids))
    i = np.arange(n)
    centres = np.stack([(i % cols) * cell, -(i // cols) * cell * (1 + label_band(humanoids)), np.zeros(n)], axis=1)
    return float(cell), centres


# width / height of a grid view (a 1400 x 900 window less the collapsed time panel and the summary)
GRID_VIEW_ASPECT = 2.0
GRID_MARGIN = 1.02  # the grid fills 1 / margin of its view: cells as wide as the labels allow


def grid_columns(n: int, pitch: float) -> int:
    """Columns that make the cells largest on screen when ``n`` cells (rows ``pitch`` cell
    widths apart) fill a ``GRID_VIEW_ASPECT`` view."""
    if n < 1:
        return 1
    best = max(range(1, n + 1), key=lambda c: (min(GRID_VIEW_ASPECT / c, 1 / (-(-n // c) * pitch)), -c))
    return int(best)


def grid_label(info: dict | None) -> str:
    """A humanoid in one line: ``#rank sim labels`` (or ``reference labels``; ``-`` for no
    label), then ``TRUNCATED n/k+1`` when its window runs past its trajectory's end (the live
    viser GUI's note; a grid cell draws :func:`cell_label_lines`). The dataset index and the
    rest are in the entity's hover data."""
    info = info or {}
    head = f"#{info['rank']} {fixed(info['similarity'])}" if info.get("role") == "neighbour" else "reference"
    labels = ",".join(info.get("labels") or []) or "-"
    tail = f" TRUNCATED {info['states']}/{info['of']}" if info.get("truncated") else ""
    return f"{head} {labels}{tail}"


def cell_label_lines(info: dict | None) -> list[str]:
    """The text drawn in a humanoid's grid cell, one short line per fact: ``#rank sim s`` (or
    ``reference``), each behaviour label (``no label`` for none), ``trunc. n/k+1`` when its
    window runs past its trajectory's end. Each line is its own label, stacked down from the
    label band above the humanoid (:func:`label_offsets`): narrower than a cell at the grid's
    default camera, so neighbouring cells' labels do not overlap (rerun, crowded with
    multi-line labels, shows only their first lines)."""
    info = info or {}
    lines = [f"#{info['rank']} sim {fixed(info['similarity'])}" if info.get("role") == "neighbour" else "reference"]
    lines += list(info.get("labels") or []) or ["no label"]
    if info.get("truncated"):
        lines.append(f"trunc. {info['states']}/{info['of']}")
    return lines


LABEL_LINE = 0.22  # of a cell width: one label line (~20 px at rerun's label size; cells ~110 px at the grid camera)
# the size rerun 0.41 draws a label at (measured on a headless 1400 x 900 screenshot, rounded up): a box
# ``char`` px per character plus ``pad``, ``height`` px tall, centred on its point; and the grid view's size
LABEL_TEXT_PX = dict(char=7.0, pad=12.0, height=20.0)
GRID_VIEW_PX = (1400, 700)  # a 1400 x 900 window less the menu, tab bar, summary and collapsed time panel


def label_band(humanoids: list[dict]) -> float:
    """Height of the label band above every cell of a grid, in cell widths: room for the
    longest label (:func:`cell_label_lines`) plus a quarter line."""
    most = max((len(cell_label_lines(h.get("info"))) for h in humanoids), default=1)
    return LABEL_LINE * (most + 0.25)


def label_offsets(n: int, cell: float) -> np.ndarray:
    """(n, 3) positions of ``n`` label lines relative to a humanoid's centre: centred in x,
    stacked down from the top of the label band above its square (z just above the floor)."""
    y = cell / 2 + (LABEL_LINE * (n + 0.25) - LABEL_LINE * (np.arange(n) + 0.5)) * cell
    return np.stack([np.zeros(n), y, np.full(n, 0.05)], axis=1)


def cell_bounds(cell: float, band: float) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (x, y) corners of a cell, its square and the label band above, relative to its centre."""
    return np.array([-cell / 2, -cell / 2]), np.array([cell / 2, cell / 2 + band * cell])


def grid_eye(centres: np.ndarray, cell: float, band: float = 0.0, aspect: float = GRID_VIEW_ASPECT,
             fov_y_deg: float = 55.0) -> dict:
    """A camera above a grid (nearly top-down, tilted ``GRID_TILT_DEG`` towards -y, so far rows are
    little shrunk) at the nearest distance where the whole grid's floor (label bands included), seen
    in perspective, fits a view of width/height ``aspect`` with rerun's vertical field of view, its
    near row too (:func:`fit_eye`): ``{"position", "look_target"}``, z up."""
    lo, hi = centres.min(axis=0) - cell / 2, centres.max(axis=0) + cell / 2
    hi[1] += band * cell
    lo[2] = hi[2] = 0.0
    corners = np.array([[x, y, 0.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
    position, target = fit_eye(lo, hi, np.radians(fov_y_deg), aspect, corners, (GRID_MARGIN - 1) * cell,
                               elevation_deg=90.0 - GRID_TILT_DEG, margin=GRID_MARGIN)
    return {"position": tuple(position), "look_target": tuple(target)}


GRID_TILT_DEG = 6.0  # the grid camera's angle from vertical: a little perspective to read the bodies' height


OVERLAY_ELEVATION_DEG = 12.0  # the overlay camera's angle above the horizon: side-on, as the paper's figure
OVERLAY_MARGIN = 1.08  # the overlay's box fills 1 / margin of its view's limiting side
OVERLAY_VIEW_ASPECT = 1.0  # width / height of one method's overlay view (two side by side in a 1400 x 900 window)
RERUN_FOV_Y = np.radians(55.0)  # rerun's default vertical field of view of a 3-D view


def fit_eye(lo, hi, fov_y: float, aspect: float, inside=(), pad: float = 0.0,
            elevation_deg: float = OVERLAY_ELEVATION_DEG, margin: float = OVERLAY_MARGIN) -> tuple:
    """(position, target) of a camera looking side-on (from -y, raised by ``elevation_deg``) at the
    centre of the box ``lo``..``hi``, at the nearest distance where the view spans ``margin`` times the
    box at the target and every point of ``inside`` (the humanoids' geoms, each ``pad`` around, and
    their titles) is in the perspective view, of vertical field of view ``fov_y`` (radians) and
    width / height ``aspect``; z up. (The box's corners need not be in view: at a deep box's near
    corners, where no body is, they would push the camera far back.)"""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    mid = (lo + hi) / 2
    e = np.radians(elevation_deg)
    back = np.array([0.0, -np.cos(e), np.sin(e)])  # from the target towards the eye
    right, up = np.array([1.0, 0.0, 0.0]), np.array([0.0, np.sin(e), np.cos(e)])
    tan_y = np.tan(fov_y / 2)

    def across(rel: np.ndarray, grow: float) -> np.ndarray:  # the depth at which each point's offset fills the view
        return np.maximum((np.abs(rel @ right) + grow) / (tan_y * aspect), (np.abs(rel @ up) + grow) / tan_y)

    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) - mid
    rel = np.asarray(inside, np.float64).reshape(-1, 3) - mid
    # a point is in view when its offset across fits its depth, D - rel.back
    distance = max(margin * float(across(corners, 0.0).max()), float((across(rel, pad) + rel @ back).max(initial=0)))
    return mid + distance * back, mid


class HumanoidKinematics:
    """Geom poses of the humanoid (every geom on a non-world body) of an env's MuJoCo ``model``
    (``env.unwrapped.model``) for qpos sequences."""

    def __init__(self, model: mujoco.MjModel):
        self.model = m = model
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
        self.reach = self.radius + self.half_length  # how far a geom's surface gets from its centre
        self.names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)) or f"geom{g}" for g in self.geoms]

    def bounds(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) corners of the box holding every geom of humanoids posed at ``pos`` (..., G, 3),
        each geom grown by its reach (radius plus half length)."""
        reach = self.reach[:, None]
        p = np.asarray(pos, np.float64).reshape(-1, len(self.geoms), 3)
        return (p - reach).min(axis=(0, 1)), (p + reach).max(axis=(0, 1))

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
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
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


def write_rrd(path: str | Path, groups: list[dict], dt: float, model: mujoco.MjModel, *, summary: str | None = None,
              app_id: str = "probe-neighbours", progress: bool = False, active_tab: int = 0) -> dict:
    """Write a rerun recording of humanoid groups, posed on the env's MuJoCo ``model`` and ``dt``
    seconds apart, to ``path``: per group an overlay view (the
    reference and its top three) and a grid view (every humanoid in its own cell), as two tabs
    of the blueprint (``active_tab`` 0, the overlays, opens). ``progress`` shows a bar over the
    humanoids logged.

    A humanoid's ``"frames"`` (uint8 (T, H, W, 3): a visual dataset's images of its states) are logged as images
    beside it (:mod:`viz.rerun_frames`).

    Returns facts: entity paths of the humanoids, frames (the longest replay), cell width per group and the image
    entities of the frames."""
    path = Path(path)
    kin = HumanoidKinematics(model)
    with atomic_recording(path, app_id, recording_id=f"{app_id}-{path.parent.name}") as rec:
        facts = _log_groups(rec, groups, kin, dt, summary, progress, active_tab)
    return dict(path=str(path), **facts)


def _floor(rec, path: str, centre, half_x: float, half_y: float | None = None) -> None:
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    half_y = half_x if half_y is None else half_y
    rec.log(path, rr.Boxes3D(centers=[[centre[0], centre[1], -0.005]], half_sizes=[[half_x, half_y, 0.005]],
                             colors=[[60, 66, 80, 255]], fill_mode=rr.components.FillMode.Solid), static=True)


def replay_blueprint(groups: list[dict], summary: bool, dt: float, active_tab: int = 0,
                     overlay_boxes: dict | None = None):
    """The blueprint of a replay recording: per group an overlay view (the reference and its top
    three), and, for groups of more than one humanoid, a grid view; the overlays share the
    first tab (open), each grid has a tab of its own, the summary text below; the frame timeline plays in real time
    (1 / dt frames per second), looping. Groups whose humanoids carry frames (a visual dataset's images,
    :mod:`viz.rerun_frames`) show the overlay's frames under its overlay and every frame in a tab of their own,
    after the grids. ``active_tab`` picks the tab that opens (0: the
    overlays; 1: the first method's grid). Every view's name starts with the method's title.
    ``overlay_boxes[name]`` (:func:`overlay_boxes`: the box the overlay's humanoids fill over the
    replay, and their geoms) frames that overlay's camera side-on (:func:`fit_eye`); without it the
    camera is rerun's own."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun.blueprint as rrb

    from viz import rerun_frames

    overlays, grids, panels = [], [], []
    for group in groups:
        framed = rerun_frames.has_frames(group)
        view = _overlay_view(group, (overlay_boxes or {}).get(group["name"]), framed)
        overlays.append(rrb.Vertical(view, rerun_frames.overlay_view(group, OVERLAY_HUMANOIDS),
                                     row_shares=[OVERLAY_FRAMES_SHARE[0], OVERLAY_FRAMES_SHARE[1]])
                        if framed else view)
        if len(group["humanoids"]) >= 2:
            grids.append(_grid_view(group))
            if framed:
                panels.append(rerun_frames.panel_view(group))
    layout = rrb.Horizontal(*overlays, name="overlay (paper figure)")
    if grids:  # one tab per method's grid: a whole window for its cells
        layout = rrb.Tabs(layout, *grids, *panels, active_tab=active_tab, name="views")
    if summary:
        layout = rrb.Vertical(layout, rrb.TextDocumentView(origin="/summary", name="summary"), row_shares=[6, 1])
    # the time panel collapsed to its playback bar: the views get the height
    return rrb.Blueprint(layout, rrb.TimePanel(state="collapsed", timeline="frame", play_state="playing",
                                               loop_mode="all", fps=1.0 / dt),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


OVERLAY_FRAMES_SHARE = (3, 1)  # heights of an overlay view and of its frames under it, with frames


def _overlay_view(group: dict, box: dict | None, framed: bool):
    """One group's overlay view, its camera framed on ``box`` (:func:`overlay_boxes`; rerun's own without), in a
    view the frames below (``framed``) leave shorter."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun.blueprint as rrb

    g, hs = group["name"], group["humanoids"]
    title, eye = group.get("title", g), {}
    if box is not None:
        aspect = OVERLAY_VIEW_ASPECT * (sum(OVERLAY_FRAMES_SHARE) / OVERLAY_FRAMES_SHARE[0] if framed else 1.0)
        position, target = fit_eye(box["lo"], box["hi"], RERUN_FOV_Y, aspect, box["points"], box["pad"])
        eye = dict(eye_controls=rrb.archetypes.EyeControls3D(position=tuple(position), look_target=tuple(target),
                                                              eye_up=(0, 0, 1)))
    if len(hs) < 2:  # a single replay (probe replay): the overlay is all there is
        return rrb.Spatial3DView(origin=f"/{g}/overlay", name=title, **eye)
    return rrb.Spatial3DView(origin=f"/{g}/overlay", name=f"{title}: reference + top "
                             f"{min(OVERLAY_HUMANOIDS, len(hs)) - 1} (grey; blue, yellow, red)", **eye)


def _grid_view(group: dict):
    """One group's grid view, its camera above the whole grid (:func:`grid_eye`)."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun.blueprint as rrb

    g, hs = group["name"], group["humanoids"]
    cell, centres = grid_cells(hs)
    return rrb.Spatial3DView(origin=f"/{g}/grid", name=f"{group.get('title', g)}: grid, all {len(hs) - 1} neighbours",
                             eye_controls=rrb.archetypes.EyeControls3D(**grid_eye(centres, cell, label_band(hs)),
                                                                       eye_up=(0, 0, 1)))


def overlay_boxes(groups: list[dict], kin: HumanoidKinematics) -> dict:
    """Per group name, ``{"lo", "hi", "points", "pad"}``: the box every geom of its overlay's humanoids
    (each at its own start, as logged) stays in over the whole replay (:meth:`HumanoidKinematics.bounds`),
    those geoms' centres at every frame, (n, 3), and the farthest a geom reaches from its centre."""
    boxes = {}
    for group in groups:
        pos = np.concatenate([kin.poses(h["qpos"])[0].reshape(-1, 3) for h in group["humanoids"][:OVERLAY_HUMANOIDS]])
        lo, hi = kin.bounds(pos)
        boxes[group["name"]] = dict(lo=lo, hi=hi, points=pos, pad=float(kin.reach.max()))
    return boxes


def _log_groups(rec, groups: list[dict], kin: HumanoidKinematics, dt: float, summary: str | None,
                progress: bool = False, active_tab: int = 0) -> dict:
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    from viz import rerun_frames

    # the blueprint first: a viewer opens on the layout at once, while the data streams in
    rec.send_blueprint(replay_blueprint(groups, bool(summary), dt, active_tab, overlay_boxes(groups, kin)))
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
        band = label_band(hs)
        cells[g] = cell
        c_lo, c_hi = cell_bounds(cell, band)
        lo, hi = centres[:, :2].min(axis=0) + c_lo, centres[:, :2].max(axis=0) + c_hi
        _floor(rec, f"/{g}/grid/floor", (lo + hi) / 2, float(hi[0] - lo[0]) / 2, float(hi[1] - lo[1]) / 2)
        for h, c in zip(hs, centres):
            ent = f"/{g}/grid/{h['slot']}"
            rec.log(ent, rr.Transform3D(translation=c), static=True)
            rec.log(f"{ent}/cell", rr.LineStrips3D([[[x, y, 0.01] for x, y in
                                                    ((c_lo[0], c_lo[1]), (c_hi[0], c_lo[1]), (c_hi[0], c_hi[1]),
                                                     (c_lo[0], c_hi[1]), (c_lo[0], c_lo[1]))]],
                                                  colors=[[150, 150, 160, 255]], radii=0.01), static=True)
            # one label per line, centred in the cell (rerun centres a label on its point)
            lines = cell_label_lines(h.get("info"))
            rec.log(f"{ent}/label", rr.Points3D(label_offsets(len(lines), cell), radii=0.02,
                                                colors=[label_color(h["color"])] * len(lines), labels=lines,
                                                show_labels=True), static=True)
            shifted = np.array(h["qpos"], np.float64)
            shifted[:, :2] += grid_shift(shifted)[:2]
            frames = max(frames, log_humanoid(rec, ent, kin, shifted, h["color"], dt, h.get("info")))
            entities.append(ent)
            bar.update()
    images = []
    for group in groups:  # the frames last: the 3-D views a viewer opens on fill in first
        if rerun_frames.has_frames(group):
            images += rerun_frames.log_panel(rec, group, dt, label_color)
    bar.close()
    return {"entities": entities, "frames": int(frames), "cell_m": cells, "images": images}
