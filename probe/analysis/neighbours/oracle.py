"""The ``oracle`` encoder of ``probe neighbours``: hand-made features of a humanoid segment that
see its whole window, a ceiling for the label agreement a learned φ(s_t, s_g) can reach
(studies/n1-neighbours.md).

The window t .. g (g = min(t + k, trajectory end), the embedding's own goal) is cut into
:data:`PARTS` equal parts at the boundaries b_0 = t, ..., b_PARTS = g. Per segment:

- the root's (x, y) displacement over each part, rotated into the torso's heading frame at
  the part's start (forward, left): 2 x PARTS numbers;
- the head height at each boundary: PARTS + 1 numbers;
- the heading change over each part (wrapped, left positive): PARTS numbers.

Each feature is then z-scored over all segments, so no unit dominates the cosine.
"""

from __future__ import annotations

import time

import numpy as np

from probe.analysis.encoders.base import Encoder
from probe.analysis.neighbours.labels import wrap_angle
from probe.data import behaviours

PARTS = 4
FEATURES = 2 * PARTS + (PARTS + 1) + PARTS


def boundaries(starts: np.ndarray, goals: np.ndarray, parts: int = PARTS) -> np.ndarray:
    """(N, parts + 1) dataset indices b_0 = start .. b_parts = goal, equally spaced (rounded)."""
    starts = np.asarray(starts, np.int64)
    span = np.asarray(goals, np.int64) - starts
    frac = np.arange(parts + 1) / parts
    return starts[:, None] + np.rint(span[:, None] * frac[None, :]).astype(np.int64)


def window_features(qpos: np.ndarray, starts: np.ndarray, goals: np.ndarray, parts: int = PARTS) -> np.ndarray:
    """(N, 2 parts + (parts + 1) + parts) raw features of windows [start, goal] (module docstring)."""
    qpos = np.asarray(qpos, np.float64)
    b = boundaries(starts, goals, parts)
    xy = qpos[:, :2]
    heading = behaviours.heading_xy(qpos)
    angle = np.arctan2(heading[:, 1], heading[:, 0])
    head = behaviours.head_height(qpos)
    a, z = b[:, :-1], b[:, 1:]  # each part's first and last state
    d = xy[z] - xy[a]  # (N, parts, 2)
    h = heading[a]
    forward = np.sum(d * h, axis=-1)
    left = d[..., 1] * h[..., 0] - d[..., 0] * h[..., 1]  # component along the heading turned +90°
    displacement = np.stack([forward, left], axis=-1).reshape(len(b), 2 * parts)
    turn = wrap_angle(angle[z] - angle[a])
    return np.concatenate([displacement, head[b], turn], axis=1)


def zscore(features: np.ndarray) -> np.ndarray:
    """Columns scaled to zero mean and unit standard deviation (a constant column stays 0)."""
    f = np.asarray(features, np.float64)
    sd = f.std(axis=0)
    return (f - f.mean(axis=0)) / np.where(sd > 0, sd, 1.0)


def oracle_embeddings(data: dict, index) -> np.ndarray:
    """(segments, FEATURES) float32 oracle embedding of every segment of a
    :class:`probe.data.segments.SegmentIndex` (window t .. min(t + k, trajectory end))."""
    starts = index.starts
    return zscore(window_features(data["qpos"], starts, index.goal_indices(starts, index.k))).astype(np.float32)


class OracleEncoder(Encoder):
    """The oracle as an encoder: it sees the whole window in qpos, so it embeds segments only."""

    kind = "oracle"
    hand_made = True

    def __init__(self):
        super().__init__("oracle", None, FEATURES, {"kind": "oracle", "path": None, "sha256": None}, {"step": 0})

    def forward(self, s: np.ndarray, g: np.ndarray, device: str) -> np.ndarray:
        """Never: the oracle is a function of a segment's window, not of (s, g)."""
        raise NotImplementedError("the oracle embeds segments (their qpos windows) only")

    def embed_segments(self, segments, progress: bool = True, device: str = "cpu") -> tuple[np.ndarray, dict, object]:
        """:func:`oracle_embeddings` of every segment at the inputs' k."""
        # torch (~0.7 s, SegmentIndex) only when the oracle embeds: probe --help imports the search that names it
        from probe.data.segments import SegmentIndex

        t0 = time.perf_counter()
        k = segments.index.k
        index = SegmentIndex(segments.data, k, 1)
        seconds = round(time.perf_counter() - t0, 3)
        return (oracle_embeddings(segments.data, index),
                dict(method="oracle", k=int(k), step=0, cached=False, seconds=seconds, features=FEATURES,
                     rule=__doc__.split("\n\n")[1].replace("\n", " ")), index)
