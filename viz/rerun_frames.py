"""The frames of replayed segments as images in a rerun recording: a visual dataset's observations
s_t, ..., s_{t+k} of the reference and of every neighbour, one image per replay frame, on the replay's own
``frame`` and ``time`` timelines, so that each image shows the state the humanoid beside it is in.

A humanoid of a group (:mod:`viz.rerun_humanoid`) carries its frames as ``"frames"``: uint8 ``(T, H, W, 3)``,
one per replayed state. Each goes to ``/<group>/frames/<slot>``: a static 2-D position in the group's panel
(Transform3D), a border in the humanoid's colour and a caption (static), the image format once (static) and
then the pixels per frame with ``send_columns`` (rerun's style: static geometry once, per-frame data after).
The panel lays the frames out in rank order, :data:`MIN_COLUMNS` or more a row, so its first row holds the
reference and the top three: the overlay's humanoids (:func:`overlay_view`); :func:`panel_view` shows them all.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

GAP = 8  # px between two frames of a panel
CAPTION = 16  # px of caption band under each frame
MIN_COLUMNS = 4  # the first row of a panel holds the overlay's humanoids: the reference and its top three
PANEL_ASPECT = 1400 / 770  # width / height of a whole-window 2-D view (a 1400 x 900 window less menus and bars)


def has_frames(group: dict) -> bool:
    """Whether a group's humanoids carry frames (a visual dataset's images)."""
    return any(h.get("frames") is not None for h in group["humanoids"])


def frame_size(group: dict) -> tuple[int, int]:
    """(width, height) in pixels of the group's frames (its first humanoid with frames)."""
    f = next(h["frames"] for h in group["humanoids"] if h.get("frames") is not None)
    return int(f.shape[2]), int(f.shape[1])


def panel_columns(n: int, size: tuple[int, int]) -> int:
    """Columns of a panel of ``n`` frames of ``size`` that draw them largest in a :data:`PANEL_ASPECT` view,
    at least :data:`MIN_COLUMNS` (or ``n``, when fewer)."""
    w, h = size[0] + GAP, size[1] + CAPTION + GAP
    if n < 1:
        return 1
    best = max(range(1, n + 1), key=lambda c: (min(PANEL_ASPECT * 1.0 / (c * w), 1.0 / (-(-n // c) * h)), -c))
    return int(max(best, min(MIN_COLUMNS, n)))


def panel_positions(n: int, size: tuple[int, int], columns: int) -> np.ndarray:
    """(n, 2) top-left corners (x right, y down) of ``n`` frames of ``size`` laid out ``columns`` a row."""
    i = np.arange(n)
    return np.stack([(i % columns) * (size[0] + GAP), (i // columns) * (size[1] + CAPTION + GAP)], axis=1).astype(
        np.float32)


def panel_bounds(n: int, size: tuple[int, int], columns: int) -> tuple[list[float], list[float]]:
    """(x range, y range) of a panel of ``n`` frames, a gap all round."""
    rows = -(-n // columns)
    return ([-GAP / 2, min(n, columns) * (size[0] + GAP) - GAP / 2],
            [-GAP / 2, rows * (size[1] + CAPTION + GAP) - GAP / 2])


def caption(info: dict | None) -> str:
    """A frame's caption: ``reference`` or ``#rank sim``."""
    info = info or {}
    if info.get("role") == "neighbour":
        return f"#{info['rank']} {float(info['similarity']):.3f}"
    return "reference"


def log_frames(rec, path: str, frames: np.ndarray, corner, colors: tuple, label: str, dt: float) -> int:
    """Log one humanoid's frames at entity ``path``: its position ``corner`` in the panel, border and caption
    (``label``; ``colors``: the border's and the caption's) once, the image format once, then one image per frame,
    ``dt`` seconds apart; returns the frames logged."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun as rr

    frames = np.ascontiguousarray(frames, np.uint8)
    T, H, W = frames.shape[:3]
    rec.log(path, rr.Transform3D(translation=[float(corner[0]), float(corner[1]), 0.0]), static=True)
    color, text_color = colors
    rgba = [*[int(c) for c in color[:3]], 255]
    rec.log(f"{path}/border", rr.LineStrips2D([[[-1, -1], [W + 1, -1], [W + 1, H + 1], [-1, H + 1], [-1, -1]]],
                                               colors=[rgba], radii=1.0, draw_order=20.0), static=True)
    rec.log(f"{path}/caption", rr.Points2D([[W / 2, H + CAPTION / 2]], radii=0.5, colors=[text_color],
                                           labels=[label], show_labels=True, draw_order=30.0), static=True)
    image = f"{path}/image"
    fmt = rr.components.ImageFormat(width=W, height=H, color_model="RGB", channel_datatype="U8")
    rec.log(image, rr.Image.from_fields(format=fmt), static=True)
    rec.send_columns(image, indexes=[rr.TimeColumn("frame", sequence=np.arange(T)),
                                     rr.TimeColumn("time", duration=np.arange(T) * dt)],
                     columns=rr.Image.columns(buffer=frames.reshape(T, -1)))
    return int(T)


def log_panel(rec, group: dict, dt: float, tint: Callable = tuple) -> list[str]:
    """Log the frames of every humanoid of ``group`` that carries them under ``/<group>/frames``
    (:func:`log_frames`, laid out by :func:`panel_positions`), each caption in ``tint`` of its humanoid's colour
    (:func:`viz.rerun_humanoid.label_color`: readable on rerun's label box); returns their image entities."""
    g, hs = group["name"], group["humanoids"]
    size = frame_size(group)
    corners = panel_positions(len(hs), size, panel_columns(len(hs), size))
    out = []
    for h, corner in zip(hs, corners):
        if h.get("frames") is None:
            continue
        log_frames(rec, f"/{g}/frames/{h['slot']}", h["frames"], corner, (h["color"], tint(h["color"])),
                   caption(h.get("info")), dt)
        out.append(f"/{g}/frames/{h['slot']}/image")
    return out


def overlay_view(group: dict, overlay_humanoids: int):
    """The 2-D view of the overlay's humanoids' frames (the panel's first row): under the group's overlay."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun.blueprint as rrb

    g, hs = group["name"], group["humanoids"][:overlay_humanoids]
    size = frame_size(group)
    x, y = panel_bounds(len(hs), size, len(hs))
    return rrb.Spatial2DView(origin=f"/{g}/frames", contents=[f"/{g}/frames/{h['slot']}/**" for h in hs],
                             name=f"{group.get('title', g)}: frames s_t .. s_t+k", visual_bounds=rrb.VisualBounds2D(
                                 x_range=x, y_range=y))


def panel_view(group: dict):
    """The 2-D view of every humanoid's frames of ``group``, in rank order: a tab of its own."""
    # rerun (~0.3 s) only when a recording is written: this module is imported on paths that write none
    import rerun.blueprint as rrb

    g, hs = group["name"], group["humanoids"]
    size = frame_size(group)
    x, y = panel_bounds(len(hs), size, panel_columns(len(hs), size))
    return rrb.Spatial2DView(origin=f"/{g}/frames", name=f"{group.get('title', g)}: frames, reference + all "
                             f"{len(hs) - 1} neighbours", visual_bounds=rrb.VisualBounds2D(x_range=x, y_range=y))
