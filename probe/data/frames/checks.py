"""The layout policy of a dataset's observations: state vectors for a state family, uint8 frames for a visual one.

A state family (``pointmaze``, ``humanoidmaze``, ...) reads float32 or float64 ``(steps, width)`` observations; a
visual family (``visual-humanoidmaze``, ``visual-cube``, ...) reads OGBench's uint8 frames ``(steps, 64, 64, 3)``,
channel-last, and nothing else: a uint8 image is never converted to float for a state family, and a float image or a
channel-first ``(steps, 3, 64, 64)`` array is never reordered or rescaled for a visual one. Each refusal is one line.
With no family (a loader called after the family was checked), either layout passes, each as its family would read
it. Only the header is read here (shape and dtype), never the frames.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.config.defaults import VISUAL_FAMILIES, base_family, is_visual
from probe.core.errors import ProbeError

FRAME_SHAPE = (64, 64, 3)  # OGBench's visual observations: one uint8 64x64 RGB frame per step, channel-last


def is_frame_header(shape: tuple[int, ...], dtype: np.dtype) -> bool:
    """Whether a member's header is that of OGBench's frames: uint8 ``(steps, 64, 64, 3)``."""
    return np.dtype(dtype) == np.uint8 and len(shape) == 4 and tuple(shape[1:]) == FRAME_SHAPE


def check_observation_layout(shape: tuple[int, ...], dtype: np.dtype, family: str | None, path: str | Path) -> None:
    """ProbeError (one line) unless observations of ``shape`` and ``dtype`` are what ``family`` reads: frames for a
    visual family, 2-D float states for a state family, either for ``family`` None."""
    dtype = np.dtype(dtype)
    if family is not None and is_visual(family):
        _check_frames(shape, dtype, family, path)
    elif family is None and dtype == np.uint8:
        _check_frames(shape, dtype, "a visual family", path)
    elif dtype == np.uint8 or len(shape) == 4:
        twin = "visual-" + family if family and "visual-" + family in VISUAL_FAMILIES else None
        raise ProbeError(f"{path}: observations are images {tuple(shape)} {dtype}, but {family or 'a state family'} "
                         "reads state vectors (steps, width) of float32 or float64"
                         + (f": use the visual name (--env {twin})" if twin else ""))
    elif len(shape) != 2:
        raise ProbeError(f"{path}: observations must be 2-D (steps, dim), got shape {tuple(shape)}")


def _check_frames(shape: tuple[int, ...], dtype: np.dtype, family: str, path: str | Path) -> None:
    """ProbeError unless ``(shape, dtype)`` is uint8 ``(steps, 64, 64, 3)``; each wrong layout its own message."""
    want = f"(steps, {', '.join(map(str, FRAME_SHAPE))})"
    shape = tuple(shape)
    if len(shape) == 2:
        raise ProbeError(f"{path}: observations are state vectors {shape} {dtype}, but {family} reads uint8 frames "
                         f"{want}" + (f": use the state name ({base_family(family)})" if is_visual(family) else ""))
    if len(shape) == 4 and shape[1] == FRAME_SHAPE[2] and tuple(shape[2:]) == FRAME_SHAPE[:2]:
        raise ProbeError(f"{path}: observations are channel-first (NCHW) {shape}; probe reads OGBench's "
                         f"channel-last frames {want} (save np.transpose(obs, (0, 2, 3, 1)))")
    if len(shape) == 4 and dtype.kind == "f":
        raise ProbeError(f"{path}: observations are {dtype} images; probe reads uint8 frames (0-255) as OGBench "
                         "stores them, never rescaled (save np.round(obs * 255).astype(np.uint8) if in [0, 1])")
    if dtype != np.uint8:
        raise ProbeError(f"{path}: observations have dtype {dtype} and shape {shape}; {family} reads uint8 frames "
                         f"{want}")
    if not is_frame_header(shape, dtype):
        raise ProbeError(f"{path}: observations have shape {shape}; {family} reads uint8 frames {want} (64x64 RGB, "
                         "as OGBench renders them)")
