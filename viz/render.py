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


def grid_frames(rows: list[list[dict]], tile: tuple[int, int] = TILE, title: str | None = None):
    """Yield (H, W, 3) frames of a grid: ``rows[r][c]`` = {"qpos": (T, nq), "color", "caption"}.
    Shorter replays hold their last pose, captioned so; the video lasts as long as the longest.
    ``title`` (e.g. the dataset's name, source and size) is drawn in a strip above the grid."""
    r = TileRenderer(*tile)
    try:
        ncols = max(len(row) for row in rows)
        T = max(len(c["qpos"]) for row in rows for c in row)
        blank = np.zeros((tile[1], tile[0], 3), np.uint8)
        strip = banner(ncols * tile[0], title) if title else None
        for t in range(T):
            lines = []
            for row in rows:
                tiles = [r.render(c["qpos"][min(t, len(c["qpos"]) - 1)], c["color"],
                                  c.get("caption", "") + (f"\nframe {t}" if j == 0 else "")
                                  + ("\nwindow ended: last pose held" if t >= len(c["qpos"]) else ""))
                         for j, c in enumerate(row)]
                tiles += [blank] * (ncols - len(tiles))
                lines.append(np.concatenate(tiles, axis=1))
            yield np.concatenate(([strip] if strip is not None else []) + lines, axis=0)
    finally:
        r.close()


def write_mp4(path: str | Path, rows: list[list[dict]], fps: float, tile: tuple[int, int] = TILE,
              png_frame: int | None = None, png_path: str | Path | None = None, progress: bool = False,
              title: str | None = None) -> dict:
    """Render the grid to an H.264 mp4 (through a temp file and a rename); optionally save one
    frame as a PNG; ``progress`` shows a bar over the frames; ``title`` is drawn above the grid
    on every frame (:func:`grid_frames`). Returns facts (frames, size, fps, title)."""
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
    return {"path": str(path), "frames": n, "size": [int(shape[1]), int(shape[0])] if shape else None,
            "fps": float(fps), "title": title}
