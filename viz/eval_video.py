"""Offscreen video of `probe eval --video N`: the first N evaluation episodes, one after another.

Frames come from the env's own MuJoCo model and data, seen through OGBench's top-down
maze camera (``env.unwrapped.custom_camera``), rendered by a ``mujoco.Renderer`` of our
own rather than the env's ``render()``: that one keeps shadows, reflections and
multisampling on, measured here at ~245 ms per 200x200 frame against ~6 ms with them
off (2-core loaded machine, EGL on Mesa llvmpipe). Each frame carries a caption (task,
episode, step, and the outcome on the last frame). An episode gives the frames of steps
0, every, 2·every, … and always its last step.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from probe.core.errors import ProbeError
from probe.core.io import atomic_path

DEFAULT_EVERY = 4
DEFAULT_SIZE = 200  # pixels, square frames
DEFAULT_FPS = 30


class EvalVideo:
    """Collects frames of the first ``episodes`` evaluation episodes into one mp4.

    Use as ``observer`` of :func:`probe.evaluation.evaluate.evaluate`: calling it with (task_id,
    episode) gives a per-step callback for the first ``episodes`` episodes, else None.
    :meth:`close` finishes the file (temp file, then a rename onto ``path``); :meth:`abort`
    removes the temp file.
    """

    def __init__(self, path: str | Path, episodes: int, every: int = DEFAULT_EVERY, size: int = DEFAULT_SIZE,
                 fps: float = DEFAULT_FPS):
        if episodes < 1:
            raise ProbeError(f"--video must be at least 1 episode, got {episodes}")
        if every < 1:
            raise ProbeError(f"--video-every must be at least 1, got {every}")
        self.path = Path(path)
        self.episodes, self.every, self.size, self.fps = int(episodes), int(every), int(size), float(fps)
        self._target = None  # the open atomic_path of the mp4, once the first frame is rendered
        self.frames, self.seen = 0, 0
        self.seconds = 0.0  # rendering and encoding time, spent inside the evaluation loop
        self.episode_frames: list[int] = []
        self._writer = self._renderer = None
        self._model = None

    def __call__(self, task_id: int, episode: int):
        """The per-step callback ``(env, t, done, info)`` of this episode, or None past the first N."""
        if self.seen >= self.episodes:
            return None
        self.seen += 1
        self.episode_frames.append(0)

        def on_step(env, t: int, done: bool, info: dict) -> None:
            if t % self.every == 0 or done:
                t0 = time.perf_counter()
                caption = f"task {task_id} ep {episode}\nstep {t}"
                if done:
                    caption += "  " + ("success" if info.get("success", 0.0) > 0.5 else "failure")
                self._append(self._render(env), caption)
                self.seconds += time.perf_counter() - t0
        return on_step

    def _render(self, env) -> np.ndarray:
        # MuJoCo's renderer only when a frame is drawn: evaluate imports this module for every run
        import mujoco

        u = env.unwrapped
        if self._renderer is None or self._model is not u.model:
            self._close_renderer()
            # MuJoCo's renderer only when a frame is drawn: evaluate imports this module for every run
            from viz.render import ensure_offscreen_gl

            ensure_offscreen_gl()
            m = u.model
            m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.size)
            m.vis.global_.offheight = max(m.vis.global_.offheight, self.size)
            m.vis.quality.offsamples = 0
            self._renderer = mujoco.Renderer(m, height=self.size, width=self.size)
            self._model = m
        r = self._renderer
        r.update_scene(u.data, camera=u.custom_camera)
        flags = r.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        return r.render().copy()

    def _append(self, frame: np.ndarray, caption: str) -> None:
        # imageio-ffmpeg only when a video is written: evaluate imports this module for every run
        import imageio.v2 as imageio

        # MuJoCo's renderer only when a frame is drawn: evaluate imports this module for every run
        from viz.render import add_caption

        if self._writer is None:
            self._target = atomic_path(self.path, ".tmp.mp4")
            tmp = self._target.__enter__()
            self._writer = imageio.get_writer(str(tmp), fps=self.fps, codec="libx264", quality=7,
                                              macro_block_size=8, ffmpeg_log_level="error")
        self._writer.append_data(add_caption(frame, caption))
        self.frames += 1
        self.episode_frames[-1] += 1

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> dict:
        """Finish the mp4 and move it onto ``path``; returns facts (path, frames, frames per episode)."""
        self._close_renderer()
        if self._writer is None:
            raise ProbeError("no evaluation episode was rendered: nothing to write to the video")
        self._writer.close()
        self._writer = None
        self._target.__exit__(None, None, None)  # the rename onto path
        self._target = None
        return {"path": str(self.path), "frames": self.frames, "episode_frames": list(self.episode_frames),
                "size": [self.size, self.size], "every": self.every}

    def abort(self) -> None:
        """Drop the partial video (the temp file), leaving any earlier ``path`` as it was."""
        self._close_renderer()
        if self._writer is not None:
            try:
                self._writer.close()
            finally:
                self._writer = None
        if self._target is not None:
            aborted = RuntimeError("video aborted")
            self._target.__exit__(RuntimeError, aborted, None)  # removes the temp file, keeps path as it was
            self._target = None
