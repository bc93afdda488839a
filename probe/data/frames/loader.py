"""OGBench's compact loader for an image dataset, with the frames memory-mapped instead of read into memory.

``ogbench.load_dataset(path, ob_dtype=np.uint8, compact_dataset=True, add_info=True)`` (OGBench 1.2.2,
ogbench/utils.py) reads every member whole (``file[k][...].astype(dtype, copy=False)``, lines 33-40; qpos, qvel and
button_states, lines 42-48): 12.3 GB for a 1M-frame file. :func:`load_compact` returns the same dict, key for key,
dtype for dtype and value for value, but with ``observations`` the read-only memory map of
:func:`probe.data.frames.mapped.map_frames` (uint8 already, so OGBench's ``astype(np.uint8, copy=False)`` is that
array itself). Actions and terminals become float32 as there; ``valids`` and the rewritten ``terminals`` are
OGBench's compact format (lines 60-73): ``valids = 1 - terminals``, and ``terminals`` is 1 on each trajectory's last
two states.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probe.data.frames.mapped import map_frames
from probe.data.npz_files import FRAMES_KEY, npz_headers, read_checked

INFO_KEYS = ("qpos", "qvel", "button_states")  # OGBench's add_info keys, in its order


def load_compact(path: str | Path, cache_dir: Path | None = None) -> dict:
    """``ogbench.load_dataset(path, ob_dtype=np.uint8, compact_dataset=True, add_info=True)`` with the frames
    memory-mapped (module docstring); ``cache_dir``: where a deflated member is inflated (the default cache)."""
    path = Path(path)
    headers = npz_headers(path)
    small = read_checked(path, tuple(k for k in headers if k != FRAMES_KEY))
    dataset = {
        "observations": map_frames(path, cache_dir),
        "actions": small["actions"].astype(np.float32, copy=False),
        "terminals": small["terminals"].astype(np.float32, copy=False),
    }
    for key in INFO_KEYS:
        if key in small:
            dataset[key] = small[key]
    dataset["valids"] = 1.0 - dataset["terminals"]
    new_terminals = np.concatenate([dataset["terminals"][1:], [1.0]])
    dataset["terminals"] = np.minimum(dataset["terminals"] + new_terminals, 1.0).astype(np.float32)
    return dataset
