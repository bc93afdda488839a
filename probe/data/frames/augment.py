"""OGBench's image augmentation: a random crop of each frame, padded at its edges (``impls/utils/datasets.py``).

``augment`` (``datasets.py:283-293``): with probability ``p_aug`` per batch (``datasets.py:246-248``), each sample of
the batch gets one offset in ``[0, 2·padding]²`` with ``padding = 3``, and every frame of that sample (observation,
goals) is padded by repeating its edge pixels (``jnp.pad(..., mode='edge')``) and cropped back to its size at that
offset. The crop runs on the uint8 frames, as gathered indices: nothing is converted to float.
"""

from __future__ import annotations

import numpy as np
import torch

PADDING = 3  # OGBench datasets.py:285


def crop_offsets(rng: np.random.Generator, batch_size: int, padding: int = PADDING) -> np.ndarray:
    """(B, 2) crop offsets (rows, columns), uniform in ``[0, 2·padding]`` (``datasets.py:287``)."""
    return rng.integers(0, 2 * padding + 1, size=(batch_size, 2))


def random_crop(frames: torch.Tensor, offsets: np.ndarray, padding: int = PADDING) -> torch.Tensor:
    """Frames (B, H, W, C) each padded with its edge pixels by ``padding`` and cropped back to (H, W) at its offset:
    output pixel (i, j) of sample b is input pixel (clip(i + dy_b − padding), clip(j + dx_b − padding))."""
    b, h, w, _ = frames.shape
    off = torch.as_tensor(offsets, dtype=torch.int64, device=frames.device)
    rows = (torch.arange(h, device=frames.device)[None, :] + off[:, :1] - padding).clamp_(0, h - 1)
    cols = (torch.arange(w, device=frames.device)[None, :] + off[:, 1:] - padding).clamp_(0, w - 1)
    batch = torch.arange(b, device=frames.device)[:, None, None]
    return frames[batch, rows[:, :, None], cols[:, None, :]]


def maybe_augment(batch: dict, rng: np.random.Generator, p_aug: float, keys: tuple[str, ...] = ("s", "g")) -> dict:
    """``batch`` with its frame entries ``keys`` randomly cropped, one offset per sample shared by its frames, with
    probability ``p_aug`` (one draw per batch, as OGBench's); unchanged (no draw) when ``p_aug`` is 0."""
    if not p_aug or rng.random() >= p_aug:
        return batch
    offsets = crop_offsets(rng, len(batch[keys[0]]))
    return dict(batch, **{key: random_crop(batch[key], offsets) for key in keys})
