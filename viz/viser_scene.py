"""Humanoid replays as a recorded viser scene (``.viser`` file and a standalone ``.html``).

A viser server runs on 127.0.0.1 with a free port and no browser; its scene serializer
records the scene: static meshes once, then per frame the poses of every geom, with an
``insert_sleep(dt)`` between frames. Each group (method) has the paper's overlay (the
reference and its top three neighbours sharing the start, grey, blue, yellow, red), the
overlays side by side in one front row, and a grid behind: every humanoid in its own cell
(:func:`viz.rerun_humanoid.grid_cells`), the grids columns along +x, each cell with a floor
grid and a text label (rank, similarity, labels, truncation). The initial camera
(:func:`initial_camera`) frames the overlays side-on; the grids are one scroll out. Per
section there is one batched mesh per humanoid geom whose instances are the section's
humanoids, coloured per instance. viser quaternions are wxyz, like MuJoCo's.

A recorded scene carries no GUI (viser leaves GUI messages out of ``.viser`` files and
embedded pages); :func:`serve_scene` serves the same scene live, with a dropdown for the
method and the view and a slider for the neighbour.

The ``.viser`` format (viser 1.1): 8 bytes inner size, then a zstd stream of [8 bytes
msgpack length][msgpack {durationSeconds, messages, viserVersion, binaryBufferLengths}]
[aligned binary buffers] (the tests decode it: tests/support/recordings.py).
"""

from __future__ import annotations

import base64
import contextlib
import io
import time
from html import escape as html_escape
from pathlib import Path

import numpy as np
from tqdm import tqdm

from probe.core import io as pio
from probe.core.errors import ProbeError
from viz.rerun_humanoid import (
    LABEL_LINE,
    OVERLAY_HUMANOIDS,
    HumanoidKinematics,
    cell_bounds,
    cell_label_lines,
    fit_eye,
    grid_cells,
    grid_label,
    grid_shift,
    label_band,
    label_offsets,
)

GROUP_GAP = 1.5  # m of empty floor between two methods' columns


def capsule_mesh(radius: float, half_length: float, n_lon: int = 12, n_lat: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of a capsule centred at the origin along z (MuJoCo's convention); a
    sphere when ``half_length`` is 0."""
    rings = []
    for i in range(n_lat + 1):  # top hemisphere, pole to equator
        a = np.pi / 2 * (1 - i / n_lat)
        rings.append((np.cos(a) * radius, np.sin(a) * radius + half_length))
    for i in range(n_lat + 1):  # bottom hemisphere, equator to pole
        a = -np.pi / 2 * i / n_lat
        rings.append((np.cos(a) * radius, np.sin(a) * radius - half_length))
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    verts = np.array([(r * np.cos(p), r * np.sin(p), z) for r, z in rings for p in lon], np.float32)
    faces = []
    for i in range(len(rings) - 1):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            faces += [(a, c, b), (b, c, d)]
    return verts, np.array(faces, np.uint32)


VIEW_HINT = "drag to orbit, scroll to zoom, grids behind"  # the page has no GUI to say so


def scene_html(scene_bytes: bytes, dark_mode: bool = False, hint: str = VIEW_HINT) -> str:
    """A standalone HTML page playing a serialized scene (what viser's ``as_html`` builds,
    from bytes already serialized: the serializer can only serialize once), with ``hint`` in a
    corner of the page."""
    # viser (optional, heavy) only when a scene is written or served
    import viser

    client = Path(viser.__file__).parent / "client" / "build" / "index.html"
    html = client.read_text()
    b64 = base64.b64encode(scene_bytes).decode("ascii")
    inject = (f'<script>window.__VISER_EMBED_DATA__="{b64}";'
              f"window.__VISER_EMBED_CONFIG__={{darkMode:{'true' if dark_mode else 'false'}}};</script>")
    head_end = html.index("</head>")
    html = html[:head_end] + inject + html[head_end:]
    if not hint:
        return html
    body_end = html.rindex("</body>")
    note = ('<div id="probe-hint" style="position:fixed;top:10px;right:12px;z-index:1000;pointer-events:none;'
            'font:14px sans-serif;color:#333;background:rgba(255,255,255,0.85);padding:4px 8px;border-radius:4px">'
            f"{html_escape(hint)}</div>")
    return html[:body_end] + note + html[body_end:]


OVERLAY_PAD = 0.3  # m of floor around an overlay's root paths (the floor also holds the bodies' reach)
OVERLAY_GAP = 0.25  # m of floor between two methods' overlays (their bodies' reach, not their pads): the two
# side by side are much wider than a 1400 x 900 view, so every metre between them shrinks the humanoids
OVERLAY_SETBACK = 40.0  # m of floor between the overlays and the grids: far enough that the grids (and their labels,
# sized in metres) lie above the narrow initial view, not over the overlays' titles; one scroll out shows them


def overlay_footprint(humanoids: list[dict], reach: tuple[np.ndarray, np.ndarray] | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) (x, y) corners of the floor an overlay's humanoids (sharing their start, at the
    origin) walk on: their root paths' box, grown by ``OVERLAY_PAD``, and, where given, ``reach``
    (the (lo, hi) (x, y) of the box their geoms stay in)."""
    xy = np.concatenate([np.asarray(h["qpos"])[:, :2] for h in humanoids[:OVERLAY_HUMANOIDS]])
    lo, hi = xy.min(axis=0) - OVERLAY_PAD, xy.max(axis=0) + OVERLAY_PAD
    if reach is None:
        return lo, hi
    return np.minimum(lo, reach[0][:2]), np.maximum(hi, reach[1][:2])


def scene_layout(groups: list[dict], reaches: list | None = None) -> list[dict]:
    """Where each group's sections sit: per group ``{"name", "cell", "overlay": (3,) shared start,
    "floor": (lo, hi) (x, y) of the overlay's floor, "grid": (n, 3) cell centres}``; the grids are
    columns along +x, the overlays one row in front of (-y) them, side by side ``OVERLAY_GAP`` apart
    about the grids' middle, nearest the initial camera (:func:`frame_camera`). ``reaches``: per group,
    the (lo, hi) box its overlay's geoms stay in, relative to the shared start (:func:`overlay_reach`);
    each floor holds it."""
    out, x0 = [], 0.0
    for group in groups:
        cell, centres = grid_cells(group["humanoids"])
        centres = centres + [x0, 0.0, 0.0]
        out.append(dict(name=group["name"], cell=cell, grid=centres))
        x0 = float(centres[:, 0].max()) + cell + GROUP_GAP
    front = min(float(lay["grid"][:, 1].min()) - lay["cell"] for lay in out) - OVERLAY_SETBACK
    feet = [overlay_footprint(group["humanoids"], r) for group, r in zip(groups, reaches or [None] * len(groups))]
    x = x0 / 2 - (sum(float(hi[0] - lo[0]) for lo, hi in feet) + OVERLAY_GAP * (len(feet) - 1)) / 2
    for lay, (lo, hi) in zip(out, feet):
        at = np.array([x - lo[0], front - hi[1], 0.0])  # the footprint's back edge on the front line
        lay.update(overlay=at, floor=(at[:2] + lo, at[:2] + hi))
        x += float(hi[0] - lo[0]) + OVERLAY_GAP
    return out


def overlay_reach(kin: HumanoidKinematics, groups: list[dict], frames: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per group, the (lo, hi) box its overlay's geoms (each grown by its reach) stay in over the
    replay, relative to the shared start."""
    out = []
    for group in groups:
        over = group["humanoids"][:OVERLAY_HUMANOIDS]
        out.append(kin.bounds(_poses(kin, over, frames, np.zeros((len(over), 3)))[0]))
    return out


def _poses(kin: HumanoidKinematics, humanoids: list[dict], T: int, offsets: np.ndarray):
    """(T, H, G, 3) positions (plus each humanoid's offset) and (T, H, G, 4) quaternions;
    shorter replays hold their last pose."""
    per = [kin.poses(h["qpos"]) for h in humanoids]
    pos = np.stack([np.concatenate([p, np.repeat(p[-1:], T - len(p), 0)]) for p, _ in per], 1)
    quat = np.stack([np.concatenate([q, np.repeat(q[-1:], T - len(q), 0)]) for _, q in per], 1)
    return pos + np.asarray(offsets)[None, :, None, :], quat


def build_scene(scene, groups: list[dict], kin: HumanoidKinematics) -> tuple[list[dict], int]:
    """Add every group's overlay and grid (floors, labels, batched geom meshes at frame 0) to a
    viser scene. Returns the sections (``{"group", "view", "handles", "pos", "quat", "nodes"}``,
    ``pos``/``quat`` per geom (T, H, 3/4)) and the frame count."""
    scene.set_up_direction("+z")
    meshes = [capsule_mesh(float(r), float(h)) for r, h in zip(kin.radius, kin.half_length)]
    frames = max(len(h["qpos"]) for g in groups for h in g["humanoids"])
    sections = []
    for group, lay in zip(groups, scene_layout(groups, overlay_reach(kin, groups, frames))):
        g, hs, cell = group["name"], group["humanoids"], lay["cell"]
        title = group.get("title", g)
        over = hs[:OVERLAY_HUMANOIDS]
        at_overlay = np.repeat(lay["overlay"][None], len(over), 0)
        parts = [("overlay", over, at_overlay, at_overlay)]
        if len(hs) > 1:  # a single replay (probe replay) has no grid; there each replay is centred on its path
            parts.append(("grid", hs, lay["grid"], lay["grid"] + np.stack([grid_shift(h["qpos"]) for h in hs])))
        band = label_band(hs) if len(hs) > 1 else 0.0
        for view, members, centres, offsets in parts:
            nodes = []
            lo, hi = cell_bounds(cell, band if view == "grid" else 0.0)
            if view == "overlay":  # the overlay's floor: its footprint, relative to the shared start
                lo, hi = lay["floor"][0] - lay["overlay"][:2], lay["floor"][1] - lay["overlay"][:2]
            for i, (h, c) in enumerate(zip(members, centres)):
                if view == "grid" or i == 0:
                    nodes.append(scene.add_grid(f"/{g}/{view}/floor{i:02d}", width=float(hi[0] - lo[0]),
                                                height=float(hi[1] - lo[1]),
                                                position=tuple(c + np.r_[(lo + hi) / 2, 0.0]), cell_size=0.5,
                                                section_size=cell,
                                                plane_color=(225, 228, 235), plane_opacity=1.0,
                                                cell_color=(190, 194, 204),
                                                section_color=(90, 94, 110), section_thickness=2.0))
                if view == "grid":
                    lines = cell_label_lines(h.get("info"))  # sized in metres: they shrink with their cells
                    for j, (line, at) in enumerate(zip(lines, label_offsets(len(lines), cell))):
                        nodes.append(scene.add_label(f"/{g}/{view}/label{i:02d}_{j}", line, position=tuple(c + at),
                                                     font_size_mode="scene", font_scene_height=0.6 * LABEL_LINE * cell,
                                                     anchor="center-center"))
            pos, quat = _poses(kin, members, frames, offsets)
            text = f"{title}: " + (f"reference + top {len(members) - 1} (paper figure)" if view == "overlay"
                                   else f"all {len(hs) - 1} neighbours")
            where = dict(anchor="bottom-center", position=tuple(title_at(kin.bounds(pos)))) if view == "overlay" \
                else dict(position=tuple(centres[0] + [-cell / 2, float(hi[1]) + 0.4, 0.05]))
            nodes.append(scene.add_label(f"/{g}/{view}/title", text, **where))
            colors = np.array([h["color"][:3] for h in members], np.uint8)
            handles = [scene.add_batched_meshes_simple(
                f"/{g}/{view}/geom{j:02d}_{kin.names[j]}", verts, faces, batched_wxyzs=quat[0, :, j],
                batched_positions=pos[0, :, j], batched_colors=colors, lod="off", cast_shadow=False,
                receive_shadow=False) for j, (verts, faces) in enumerate(meshes)]
            sections.append(dict(group=g, view=view, handles=handles, nodes=nodes, pos=pos, quat=quat,
                                 offsets=np.asarray(offsets, np.float64), box=kin.bounds(pos),
                                 reach=kin.reach))
    return sections, frames


VIEW_ASPECT = 1400 / 900  # width / height of the browser window the initial camera is fitted to
VIEW_ELEVATION_DEG = 14.0  # the initial camera's angle above the horizon: low, so the overlays' depth adds little
# height to their box, but above half the fov, so the far grids lie above the view
VIEW_FOV_DEG = 20.0  # the initial camera's vertical field of view: narrow, so the overlays' near bodies loom little
# and the camera can come close enough that the humanoids fill most of the view's height
VIEW_MARGIN = 1.02  # the overlays' joint box fills 1 / margin of the view's limiting side (its width)
TITLE_RISE = 0.1  # m from the top of an overlay's humanoids to its title's baseline
TITLE_ROOM = 0.3  # m above that baseline the initial camera keeps in view: the title's text


def title_at(box: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Where an overlay's title sits (bottom-centre anchored): above the middle of its humanoids' box."""
    lo, hi = box
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + TITLE_RISE])


def surface_points(pos: np.ndarray, reach: np.ndarray, elevation_deg: float) -> np.ndarray:
    """(N, 3) points where the geoms at ``pos`` (..., G, 3), each ``reach`` (G,) around its centre,
    reach furthest across a side-on view raised by ``elevation_deg``: left, right, up and down of
    every centre (each geom's own reach, not the largest: a hand is not a torso)."""
    e = np.radians(elevation_deg)
    across = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [0.0, np.sin(e), np.cos(e)], [0.0, -np.sin(e), -np.cos(e)]])
    return (np.asarray(pos)[..., None, :] + np.asarray(reach)[:, None, None] * across).reshape(-1, 3)


def initial_camera(overlays: list[dict], fov_y: float = np.radians(VIEW_FOV_DEG), aspect: float = VIEW_ASPECT) -> dict:
    """``{"position", "look_at"}`` of a side-on camera in front of (-y) the row of overlays, looking at
    the centre of the box holding every overlay's humanoids (``overlays``: per overlay ``{"box": (lo,
    hi) over the whole replay, "pos": its geoms' centres (..., G, 3), "reach": each geom's reach}``), at
    the distance where that box fills ``1 / VIEW_MARGIN`` of an ``aspect`` window of vertical field of
    view ``fov_y`` and the geoms' surfaces and the titles above them are in view
    (:func:`viz.rerun_humanoid.fit_eye`)."""
    lo, hi = np.min([o["box"][0] for o in overlays], axis=0), np.max([o["box"][1] for o in overlays], axis=0)
    inside = [surface_points(o["pos"], o["reach"], VIEW_ELEVATION_DEG) for o in overlays]
    inside += [[title_at(o["box"]) + [0.0, 0.0, TITLE_ROOM]] for o in overlays]
    position, target = fit_eye(lo, hi, fov_y, aspect, np.concatenate(inside), 0.0,
                               elevation_deg=VIEW_ELEVATION_DEG, margin=VIEW_MARGIN)
    return {"position": tuple(position), "look_at": tuple(target)}


def frame_camera(server, sections: list[dict]) -> None:
    """Set the initial camera (recorded in ``.viser`` files, and "Reset View") to
    :func:`initial_camera` on the overlays of ``sections`` (:func:`build_scene`); the grids are
    behind them, one scroll out."""
    server.initial_camera.fov = np.radians(VIEW_FOV_DEG)
    cam = initial_camera([sec for sec in sections if sec["view"] == "overlay"], server.initial_camera.fov)
    server.initial_camera.up = (0.0, 0.0, 1.0)
    server.initial_camera.look_at = cam["look_at"]
    server.initial_camera.position = cam["position"]


def set_frame(sections: list[dict], t: int) -> None:
    """Pose every section's humanoids at frame ``t``."""
    for sec in sections:
        for j, handle in enumerate(sec["handles"]):
            handle.batched_positions = sec["pos"][t, :, j]
            handle.batched_wxyzs = sec["quat"][t, :, j]


def write_viser(viser_path: str | Path, html_path: str | Path | None, groups: list[dict], dt: float, model, *,
                progress: bool = False) -> dict:
    """Record the groups' humanoids, posed on the env's MuJoCo ``model`` (overlay and grid per
    group, :func:`build_scene`), into a ``.viser`` file (and an ``.html`` page); ``progress`` shows a
    bar over the frames. Returns facts (frames, duration, bytes, cell width per group)."""
    # viser (optional, heavy) only when a scene is written or served
    import viser

    kin = HumanoidKinematics(model)
    with contextlib.redirect_stdout(io.StringIO()):  # the server's banner: nobody opens it
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        ser = server.get_scene_serializer()
        sections, frames = build_scene(server.scene, groups, kin)
        frame_camera(server, sections)
        for t in tqdm(range(1, frames), desc="viser", unit="frame", disable=not progress, leave=False):
            ser.insert_sleep(dt)
            set_frame(sections, t)
        ser.insert_sleep(dt)
        payload = ser.serialize()
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
    pio.write_bytes_atomic(viser_path, payload)
    if html_path is not None:
        pio.write_bytes_atomic(html_path, scene_html(payload).encode())
    return {"path": str(viser_path), "frames": int(frames), "duration_s": frames * dt, "bytes": len(payload),
            "cell_m": {lay["name"]: lay["cell"] for lay in scene_layout(groups)}}


IDLE_POLL_S = 0.5  # how often a server with no client looks for one (it pushes no frames meanwhile)


def serve_scene(groups: list[dict], dt: float, *, model, host: str = "127.0.0.1",
                port: int = 8080, seconds: float | None = None, log=print) -> None:
    """Serve the scene (posed on the env's MuJoCo ``model``) live (until Ctrl-C, or ``seconds``),
    looping the replays, with a GUI: a dropdown for the method (or all), one for the view (overlay,
    grid, both) and a slider for the neighbour (0: the top three; r: only neighbour r beside the
    reference, in the overlay). ``log`` gets the address once it is served; a ``port`` that is taken
    is a ProbeError (viser would quietly move to the next free one)."""
    # viser (optional, heavy) only when a scene is written or served
    import viser

    with contextlib.redirect_stdout(io.StringIO()):  # viser's banner names the URL; ``log`` gets it
        server = viser.ViserServer(host=host, port=port, verbose=False)
    if port and server.get_port() != port:
        server.stop()
        raise ProbeError(f"--serve {port}: port {port} on {host} is taken by another program; "
                         "pick a free port (nothing was served)")
    kin = HumanoidKinematics(model)
    sections, frames = build_scene(server.scene, groups, kin)
    frame_camera(server, sections)
    names = [g["name"] for g in groups]
    method = server.gui.add_dropdown("method", ["all", *names], initial_value="all")
    view = server.gui.add_dropdown("view", ["overlay", "grid", "both"], initial_value="overlay")
    most = max(len(g["humanoids"]) - 1 for g in groups)
    rank = server.gui.add_slider("neighbour", 0, most, 1, 0, hint="0: the top three; r: neighbour r alone")
    info = server.gui.add_markdown("")
    full = {id(sec): (sec["pos"], sec["quat"]) for sec in sections}
    grid_of = {sec["group"]: sec for sec in sections if sec["view"] == "grid"}

    def refresh(_event=None) -> None:
        r = int(rank.value)
        for sec in sections:
            shown = method.value in ("all", sec["group"]) and view.value in ("both", sec["view"])
            for node in sec["handles"] + sec["nodes"]:
                node.visible = shown
            pos, quat = full[id(sec)]
            if sec["view"] == "overlay" and r > 0:  # the reference and neighbour r, both at the overlay
                g = grid_of[sec["group"]]
                k = min(r, g["pos"].shape[1] - 1)
                rows = [0, k] + [0] * (pos.shape[1] - 2)  # the spare instances hide inside the reference
                local = g["pos"][:, rows] - g["offsets"][rows][None, :, None, :]
                sec["pos"] = local + sec["offsets"][:1][None, :, None, :]
                sec["quat"] = g["quat"][:, rows]
            else:
                sec["pos"], sec["quat"] = pos, quat
        info.content = (f"neighbour {r}: " + "; ".join(grid_label(grp["humanoids"][min(r, len(grp["humanoids"]) - 1)]
                                                                  .get("info")) for grp in groups)
                        if r > 0 else "the reference (grey) and its top three neighbours (blue, yellow, red)")

    for handle in (method, view, rank):
        handle.on_update(refresh)
    refresh()
    start = time.perf_counter()
    t = 0
    log(f"serving the scene on http://{host}:{server.get_port()} (Ctrl-C stops)")
    try:
        while seconds is None or time.perf_counter() - start < seconds:
            if not server.get_clients():  # nobody watches: no frames (they cost half a core)
                time.sleep(IDLE_POLL_S)
                continue
            set_frame(sections, t)
            t = (t + 1) % frames
            time.sleep(dt)
    finally:
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
