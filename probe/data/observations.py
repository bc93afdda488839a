"""Observations on the torch side: state vectors as float32, image frames as uint8 until the encoder.

A state dataset's ``observations`` are float ``[N, obs_dim]``; a visual one's (OGBench's visual suite) uint8
``[N, H, W, C]`` frames, channel-last (``[N, 64, 64, 3]``), possibly a read-only memory map of the file. Frames are
never converted to float as a whole: :func:`obs_tensor` keeps them uint8 (zero-copy on the CPU), batches gather
rows of that tensor, and the image encoder (:class:`models.impala.ImpalaEncoder`) converts each batch itself.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch

from probe.core.devices import to_device


def is_image_array(arr) -> bool:
    """Whether an observation array is image frames: uint8 with ``[N, H, W, C]`` axes."""
    return getattr(arr, "dtype", None) == np.uint8 and getattr(arr, "ndim", 0) == 4


def observation_sizes(shape: tuple[int, ...]) -> dict:
    """The config keys of an observation array's shape: ``obs_dim`` (the width, H·W·C for frames) and, for frames,
    ``obs_shape`` ([H, W, C])."""
    shape = tuple(int(s) for s in shape)
    if len(shape) == 4:
        return {"obs_dim": int(np.prod(shape[1:])), "obs_shape": list(shape[1:])}
    return {"obs_dim": shape[1]}


def obs_tensor(arr, device: str = "cpu") -> torch.Tensor:
    """The observations as one tensor: float32 states on ``device``; uint8 frames on the CPU, without a copy (a
    memory-mapped file stays mapped and its pages are read as batches touch them), whatever ``device`` is: a
    batch of rows goes to the device (:func:`gather`), never the whole array."""
    if not is_image_array(arr):
        return torch.as_tensor(arr, dtype=torch.float32, device=device)
    with warnings.catch_warnings():  # a read-only memmap: torch warns that it cannot write; nothing writes to it
        warnings.simplefilter("ignore", UserWarning)
        return torch.from_numpy(arr)


def gather(tensor: torch.Tensor, indices, device) -> torch.Tensor:
    """Rows of ``tensor`` at integer ``indices`` (a numpy array) on ``device``: gathered where the tensor lives
    (no host sync on CUDA for a tensor already there), then moved (a batch of frames from the CPU)."""
    rows = tensor[to_device(np.asarray(indices, dtype=np.int64), tensor.device)]
    return rows if rows.device == torch.device(device) else rows.to(device, non_blocking=True)


def pairs_tensor(arr: np.ndarray, device: str = "cpu") -> torch.Tensor:
    """A batch of observations (rows of a dataset, or a user's pairs) as a tensor on ``device``, in the encoder's
    input dtype: float32 for states, uint8 for frames."""
    if is_image_array(arr):
        return torch.as_tensor(np.ascontiguousarray(arr), device=device)
    return torch.as_tensor(arr, dtype=torch.float32, device=device)
