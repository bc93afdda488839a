"""Lazy k-step segment index.

A segment at t has the state s_t, the action window a_t, a_{t+stride}, ...,
a_{t+k-stride} (k // stride actions) and a goal s_{t+i}. Training samples the goal
offset i uniformly in 1..k (interior sampling, paper App. A); embedding uses i = k.
Near a trajectory end the goal becomes the trajectory's last state and the window is
padded by repeating the last action that has a recorded outcome.

Only index arrays are stored (O(N) integers); windows are gathered per batch.
"""

from __future__ import annotations

import numpy as np
import torch

from probe.core.errors import ProbeError
from probe.data.datasets import dataset_bounds
from probe.data.observations import gather, obs_tensor


def window_len(k: int, stride: int) -> int:
    """Number of actions in a segment's window, a_t, a_{t+stride}, ..., a_{t+k-stride} (k // stride).

    The one place this is computed: :class:`SegmentIndex` uses it, and so does anything that
    rebuilds a model from a saved config (``k``, ``stride``) without a dataset at hand.
    """
    return len(range(0, int(k), int(stride)))


def rows(tensor: torch.Tensor, indices) -> torch.Tensor:
    """Rows of ``tensor`` at integer ``indices`` (a numpy array), on the tensor's device (no host sync on CUDA)."""
    return gather(tensor, indices, tensor.device)


class SegmentIndex:
    """Index of every valid segment start of a dataset, with per-step trajectory ends."""

    def __init__(self, data: dict, k: int, stride: int = 1):
        if k < 1:
            raise ProbeError(f"--k must be at least 1, got {k}")
        if stride < 1 or k % stride != 0:
            raise ProbeError(f"action stride {stride} must be >= 1 and divide k={k}")
        self.k, self.stride = int(k), int(stride)
        starts, ends = dataset_bounds(data)
        lengths = ends - starts + 1
        if lengths.max() < 2:
            raise ProbeError("every trajectory has a single state: no transitions to index")
        longest_transitions = int(lengths.max() - 1)
        if k > longest_transitions:
            raise ProbeError(f"--k {k} is longer than every trajectory "
                             f"(the longest has {longest_transitions} transitions)")
        n = len(data["observations"])
        # end_of[t]: inclusive index of the last state of t's trajectory (int32 keeps 2M steps at 8 MB).
        self.end_of = np.repeat(ends.astype(np.int32), lengths)
        assert len(self.end_of) == n
        # A start needs at least one recorded transition after it: every state but the last.
        self.starts = np.flatnonzero(np.arange(n) < self.end_of).astype(np.int64)
        self.offsets = np.arange(0, k, stride, dtype=np.int64)
        self._end_t = torch.from_numpy(self.end_of.astype(np.int64))

    def __len__(self) -> int:
        return len(self.starts)

    @property
    def window_len(self) -> int:
        """Number of actions the action encoder sees: the module's :func:`window_len` (k // stride)."""
        return window_len(self.k, self.stride)  # the module-level function (class scope is not searched)

    def goal_indices(self, t: np.ndarray, i: np.ndarray | int) -> np.ndarray:
        """Index of the goal s_{t+i}, truncated to the trajectory's last state."""
        return np.minimum(t + i, self.end_of[t])

    def action_indices(self, t: np.ndarray, single: bool = False) -> np.ndarray:
        """(B, k // stride) action indices (or (B, 1) for single-action), padded at ends."""
        offsets = self.offsets[:1] if single else self.offsets
        last_action = self.end_of[t].astype(np.int64) - 1
        return np.minimum(t[:, None] + offsets[None, :], last_action[:, None])

    def sample_goals(self, rng: np.random.Generator, t: np.ndarray, interior: bool = True) -> np.ndarray:
        """Goal indices for given starts ``t``: s_{t+i}, i ~ U{1..k} (interior) or i = k (surface), clipped."""
        i = rng.integers(1, self.k + 1, size=len(t)) if interior else self.k
        return self.goal_indices(t, i)

    def sample(self, rng: np.random.Generator, batch_size: int, interior: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Draw (t, goal index) for a batch: uniform starts, then :meth:`sample_goals`."""
        t = self.starts[rng.integers(0, len(self.starts), size=batch_size)]
        return t, self.sample_goals(rng, t, interior)


class SegmentBatcher:
    """Gathers batches of (s, g, action window) tensors from a dataset and its index."""

    def __init__(self, data: dict, index: SegmentIndex, device: str = "cpu"):
        self.index = index
        self.obs = obs_tensor(data["observations"], device)  # uint8 frames stay uint8 (and on the CPU)
        self.actions = torch.as_tensor(data["actions"], dtype=torch.float32, device=device)
        self.device = device

    def gather(self, t: np.ndarray, g: np.ndarray, single: bool = False) -> dict:
        """Batch dict: ``s`` (B, obs), ``g`` (B, obs), ``a`` (B, window * act) flattened; frames ``s``, ``g`` as
        uint8 (B, H, W, C)."""
        a = rows(self.actions, self.index.action_indices(t, single)).flatten(1)
        return {"s": gather(self.obs, t, self.device), "g": gather(self.obs, g, self.device), "a": a}

    def sample(self, rng: np.random.Generator, batch_size: int, single: bool = False, interior: bool = True) -> dict:
        """Sample and gather one training batch (its own uniform starts)."""
        t, g = self.index.sample(rng, batch_size, interior)
        return self.gather(t, g, single)

    def sample_at(self, rng: np.random.Generator, t: np.ndarray, single: bool = False, interior: bool = True) -> dict:
        """Segments at given starts ``t`` (another sampler's): draw their goals, gather the batch."""
        return self.gather(t, self.index.sample_goals(rng, t, interior), single)
