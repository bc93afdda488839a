"""Offscreen MuJoCo renders of humanoid replays (``mujoco.Renderer``).

On a CPU machine set ``MUJOCO_GL=egl`` (Mesa llvmpipe) before MuJoCo creates a context.
Shadows, reflections and multisampling are turned off (measured here: 56 ms -> 24 ms per
320x240 tile with multisampling off, on a loaded 2-core machine).

The scene is the plain OGBench humanoid model (floor, lights; no maze walls), since every
replay is centred at its own start. A video is a grid of tiles: one row per group
(method), one column per humanoid (the reference, then its top neighbours). Each tile's
camera follows its humanoid's root in the plane (same distance, azimuth and elevation in
every tile), so no humanoid walks out of its tile; the floor's checker pattern shows the
displacement.
"""

from __future__ import annotations

import functools
import os
import platform
import textwrap
from pathlib import Path

import mujoco
import numpy as np
from mujoco.rendering.classic import gl_context
from tqdm import tqdm

from probe.core.io import atomic_file, atomic_path, check_regular

TILE = (320, 240)  # (width, height) of one tile, pixels
CAMERA = dict(lookat=(0.0, 0.0, 0.6), distance=3.4, azimuth=135.0, elevation=-20.0)


@functools.lru_cache(maxsize=1)
def humanoid_model() -> mujoco.MjModel:
    """OGBench's plain humanoid model (floor and lights, no walls)."""
    # OGBench's humanoid (gymnasium, ~0.3 s) only when the model is built
    import ogbench.locomaze.humanoid as oh

    return mujoco.MjModel.from_xml_path(oh.HumanoidEnv.xml_file)


def ensure_offscreen_gl() -> None:
    """Make ``mujoco.Renderer`` use EGL when ``MUJOCO_GL=egl`` is set now, or on Linux with no
    display. MuJoCo picks its GL backend once, when ``mujoco`` is first imported; a process that
    imported it before setting ``MUJOCO_GL`` (pytest collecting modules before a fixture sets
    it, for instance) would otherwise try GLFW and fail without a display."""
    want = os.environ.get("MUJOCO_GL", "").lower().strip()
    if want not in ("egl", "") or platform.system() != "Linux" or (want == "" and os.environ.get("DISPLAY")):
        return
    current = getattr(gl_context, "GLContext", None)
    if current is not None and current.__module__.startswith("mujoco.egl"):
        return
    # EGL only when wanted: importing it needs libEGL
    from mujoco.egl import GLContext

    gl_context.GLContext = GLContext


class TileRenderer:
    """Renders one humanoid pose per call into an RGB tile with a caption."""

    def __init__(self, width: int = TILE[0], height: int = TILE[1]):
        ensure_offscreen_gl()
        self.model = humanoid_model()
        m = self.model
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
        m.vis.global_.offheight = max(m.vis.global_.offheight, height)
        m.vis.quality.offsamples = 0  # no multisampling: ~2.4x faster on llvmpipe
        self.body_geoms = np.flatnonzero(m.geom_bodyid > 0)
        m.geom_matid[self.body_geoms] = -1
        self.data = mujoco.MjData(m)
        self.renderer = mujoco.Renderer(m, height=height, width=width)
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = CAMERA["lookat"]
        self.camera.distance = CAMERA["distance"]
        self.camera.azimuth = CAMERA["azimuth"]
        self.camera.elevation = CAMERA["elevation"]
        self.width, self.height = width, height

    def render(self, qpos: np.ndarray, color, caption: str = "", follow: bool = True) -> np.ndarray:
        """(H, W, 3) uint8 image of the humanoid at ``qpos`` in ``color`` (RGB 0-255); with
        ``follow`` the camera looks at the root's (x, y), else at the start (0, 0)."""
        m, d = self.model, self.data
        self.camera.lookat[:2] = qpos[:2] if follow else CAMERA["lookat"][:2]
        rgba = np.append(np.asarray(color[:3], np.float32) / 255.0, 1.0)
        m.geom_rgba[self.body_geoms] = rgba
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        self.renderer.update_scene(d, camera=self.camera)
        flags = self.renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        img = self.renderer.render().copy()
        return add_caption(img, caption) if caption else img

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()


def add_caption(img: np.ndarray, text: str) -> np.ndarray:
    """``img`` with ``text`` (one or more lines) drawn white on black at its top left."""
    # Pillow only for captions
    from PIL import Image, ImageDraw

    im = Image.fromarray(img)
    draw = ImageDraw.Draw(im)
    for i, line in enumerate(text.splitlines()):
        draw.text((5, 4 + 12 * i), line, fill=(255, 255, 255), stroke_width=1, stroke_fill=(0, 0, 0))
    return np.asarray(im)


BANNER = 16  # pixels per line of the title strip above the grid (a multiple of the encoder's macro block, 8)


def banner(width: int, text: str) -> np.ndarray:
    """(height, width, 3) strip with ``text`` white on black, wrapped to the width (about 7 px a
    character), :data:`BANNER` pixels per line: the title above a grid."""
    lines = textwrap.wrap(text, max(width // 7, 10)) or [""]
    return add_caption(np.zeros((BANNER * len(lines), width, 3), np.uint8), "\n".join(lines))


FRAME_SCALE = 3  # a dataset frame (64 x 64) is drawn 3x (192 x 192) in the panel beside its tile


def frame_panel(frame: np.ndarray, height: int, scale: int = FRAME_SCALE) -> np.ndarray:
    """(height, W * scale, 3) uint8: a dataset frame (a visual dataset's image of the state the tile shows),
    upscaled ``scale`` times (nearest pixel), centred in height on black under a ``dataset frame`` caption."""
    f = np.repeat(np.repeat(np.asarray(frame, np.uint8), scale, axis=0), scale, axis=1)[:height]
    panel = np.zeros((height, f.shape[1], 3), np.uint8)
    top = (height - f.shape[0]) // 2
    panel[top:top + f.shape[0]] = f
    return add_caption(panel, "dataset frame") if top >= 14 else panel


def cell_tile(renderer: TileRenderer, cell: dict, t: int, first: bool) -> np.ndarray:
    """The tile of one grid cell at frame ``t``: the humanoid (its last pose held past its window, captioned so)
    and, when the cell has ``frames``, the dataset frame of the same state beside it (:func:`frame_panel`)."""
    n = len(cell["qpos"])
    tile = renderer.render(cell["qpos"][min(t, n - 1)], cell["color"],
                           cell.get("caption", "") + (f"\nframe {t}" if first else "")
                           + ("\nwindow ended: last pose held" if t >= n else ""))
    frames = cell.get("frames")
    if frames is None:
        return tile
    return np.concatenate([tile, frame_panel(frames[min(t, len(frames) - 1)], tile.shape[0])], axis=1)


def grid_frames(rows: list[list[dict]], tile: tuple[int, int] = TILE, title: str | None = None):
    """Yield (H, W, 3) frames of a grid: ``rows[r][c]`` = {"qpos": (T, nq), "color", "caption"} and, for a
    visual dataset, ``"frames"`` (uint8 (T, h, w, 3), the dataset's images of those states), drawn beside the
    humanoid (:func:`cell_tile`). Shorter replays hold their last pose, captioned so; the video lasts as long as
    the longest. ``title`` (e.g. the dataset's name, source and size) is drawn in a strip above the grid."""
    r = TileRenderer(*tile)
    try:
        width = max(sum(cell_width(c, tile) for c in row) for row in rows)  # a shorter row is padded with black
        T = max(len(c["qpos"]) for row in rows for c in row)
        strip = banner(width, title) if title else None
        for t in range(T):
            lines = []
            for row in rows:
                line = np.concatenate([cell_tile(r, c, t, j == 0) for j, c in enumerate(row)], axis=1)
                lines.append(np.pad(line, ((0, 0), (0, width - line.shape[1]), (0, 0))))
            yield np.concatenate(([strip] if strip is not None else []) + lines, axis=0)
    finally:
        r.close()


def cell_width(cell: dict, tile: tuple[int, int] = TILE) -> int:
    """Pixels a cell of :func:`grid_frames` takes across: the tile, plus its frame panel when it has frames."""
    frames = cell.get("frames")
    return tile[0] + (0 if frames is None else int(np.shape(frames)[2]) * FRAME_SCALE)


def write_mp4(path: str | Path, rows: list[list[dict]], fps: float, tile: tuple[int, int] = TILE,
              png_frame: int | None = None, png_path: str | Path | None = None, progress: bool = False,
              title: str | None = None) -> dict:
    """Render the grid to an H.264 mp4 (through a temp file and a rename); optionally save one
    frame as a PNG; ``progress`` shows a bar over the frames; ``title`` is drawn above the grid
    on every frame (:func:`grid_frames`). Returns facts (frames, size, fps, title, and the size of a dataset
    frame as drawn in the panels, ``frame_panel``, None without frames)."""
    # imageio-ffmpeg only when an mp4 is written
    import imageio.v2 as imageio

    path = Path(path)
    n, shape = 0, None
    if png_path is not None:
        check_regular(png_path)  # a symlinked or FIFO png is refused before any frame is rendered
    with atomic_path(path, ".tmp.mp4") as tmp:
        writer = imageio.get_writer(str(tmp), fps=fps, codec="libx264", quality=7, macro_block_size=8,
                                    ffmpeg_log_level="error")
        try:
            T = max(len(c["qpos"]) for row in rows for c in row)
            frames = tqdm(grid_frames(rows, tile, title), total=T, desc="mp4", unit="frame", disable=not progress,
                          leave=False)
            for i, frame in enumerate(frames):
                writer.append_data(frame)
                if png_path is not None and i == (png_frame or 0):
                    with atomic_file(png_path, ".tmp.png") as f:
                        imageio.imwrite(f, frame, format="png")
                n, shape = n + 1, frame.shape
        finally:
            writer.close()
    panel = next((list(np.shape(c["frames"])[1:3]) for row in rows for c in row if c.get("frames") is not None), None)
    return {"path": str(path), "frames": n, "size": [int(shape[1]), int(shape[0])] if shape else None,
            "fps": float(fps), "title": title,
            "frame_panel": None if panel is None else [panel[1] * FRAME_SCALE, panel[0] * FRAME_SCALE]}
