"""Segment behaviour labels for humanoid data: backward-walk, forward-walk, stand-up, fall,
turn-left, turn-right.

A segment at t covers the states s_t .. s_g with g = min(t + k, end of t's trajectory)
(the same window the embedding's goal uses, i = k). Each label has a score per segment
(its own unit, larger fits better) and a segment carries the label when its score
reaches the label's threshold. Labels are not exclusive (a turning forward walk carries
two). Every threshold lives in :data:`THRESHOLDS`.

Per-step features come from :mod:`probe.data.behaviours` (head height, upright, fallen, COM
velocity, heading vs motion); this module only adds the per-step heading change
(wrapped) and the window statistics.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from probe.core.errors import ProbeError
from probe.data import behaviours

LABELS = ("backward-walk", "forward-walk", "stand-up", "fall", "turn-left", "turn-right")

# --- thresholds (one place) -------------------------------------------------------------
# Per-step thresholds (upright, fallen, moving, forward/backward cosines) are those of
# probe.data.behaviours: UPRIGHT_HEAD, UPRIGHT_COS, FALLEN_HEAD, MOVING_SPEED, BACKWARD_COS,
# FORWARD_COS.
THRESHOLDS = dict(
    walk_share=0.6,  # backward/forward-walk: share of the window's states moving backward/forward
    walk_upright=0.8,  # ... and share of the window's states upright
    standup_rise=0.5,  # stand-up: head rise (m) from the window's lowest head to its last state,
    #                    with the lowest head below FALLEN_HEAD and the last state upright
    fall_drop=0.5,  # fall: head drop (m) from an upright first state to the window's lowest head,
    #                 the lowest below FALLEN_HEAD
    turn_angle=float(np.pi / 3),  # turn-left/right: heading change over the window (rad, left +)
    turn_upright=0.8,  # ... with at least this share of the window's states upright
    min_window=0.5,  # every label: the window (cut at a trajectory end) spans at least this share of k
)


@dataclasses.dataclass
class StepFeatures:
    """Per-step features of a whole dataset (arrays of length T)."""

    head: np.ndarray  # head height (m)
    upright: np.ndarray  # bool
    fallen: np.ndarray  # bool
    backward: np.ndarray  # bool: upright, moving, heading against the motion (behaviours.walking_backward)
    forward: np.ndarray  # bool: upright, moving, heading along the motion (behaviours.walking_forward)
    dheading: np.ndarray  # wrapped heading change from t to t+1 (rad); 0 on trajectory ends


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def step_features(qpos: np.ndarray, qvel: np.ndarray, end_of: np.ndarray | None = None) -> StepFeatures:
    """Per-step features from qpos/qvel (``end_of[t]``: last state of t's trajectory; heading
    changes across a trajectory end are zeroed)."""
    qpos = np.asarray(qpos, np.float64)
    qvel = np.asarray(qvel, np.float64)
    vel = behaviours.com_velocity(qpos, qvel)
    h = behaviours.heading_xy(qpos)
    angle = np.arctan2(h[:, 1], h[:, 0])
    dheading = np.zeros(len(qpos))
    if len(qpos) > 1:
        dheading[:-1] = wrap_angle(np.diff(angle))
        if end_of is not None:
            last = np.asarray(end_of) == np.arange(len(qpos))
            dheading[last] = 0.0
    return StepFeatures(
        head=behaviours.head_height(qpos),
        upright=behaviours.upright(qpos),
        fallen=behaviours.fallen(qpos),
        backward=behaviours.walking_backward(qpos, vel),
        forward=behaviours.walking_forward(qpos, vel),
        dheading=dheading,
    )


@dataclasses.dataclass
class SegmentLabels:
    """Scores and labels of every segment (rows in the order of ``starts``)."""

    starts: np.ndarray  # (N,) dataset index of each segment's first state
    goals: np.ndarray  # (N,) dataset index of each segment's last state
    scores: np.ndarray  # (N, len(LABELS)) float
    labels: np.ndarray  # (N, len(LABELS)) bool

    def column(self, name: str) -> int:
        """Column of a label name (ProbeError for unknown names)."""
        if name not in LABELS:
            raise ProbeError(f"unknown behaviour {name!r}: choose from {', '.join(LABELS)} or index:T")
        return LABELS.index(name)

    def counts(self) -> dict[str, int]:
        """How many segments carry each label."""
        return {name: int(self.labels[:, j].sum()) for j, name in enumerate(LABELS)}

    def base_rates(self) -> dict[str, float]:
        """Share of all segments carrying each label (what a random pick scores)."""
        n = max(len(self.starts), 1)
        return {name: float(self.labels[:, j].sum() / n) for j, name in enumerate(LABELS)}

    def names_at(self, pos: int) -> list[str]:
        """Label names of the segment at row ``pos``."""
        return [name for j, name in enumerate(LABELS) if self.labels[pos, j]]

    def scores_at(self, pos: int) -> dict[str, float]:
        """Label scores of the segment at row ``pos``."""
        return {name: round(float(self.scores[pos, j]), 4) for j, name in enumerate(LABELS)}


def window_stats(feat: StepFeatures, starts: np.ndarray, goals: np.ndarray) -> dict[str, np.ndarray]:
    """Statistics of each window [start, goal] (inclusive): shares, head extremes, heading change."""
    starts = np.asarray(starts, np.int64)
    goals = np.asarray(goals, np.int64)
    length = goals - starts + 1

    def csum(x):
        """Cumulative sum with a leading 0 (window sums by differences)."""
        return np.concatenate([[0.0], np.cumsum(np.asarray(x, np.float64))])

    def share(x):
        """Mean of x over each window."""
        c = csum(x)
        return (c[goals + 1] - c[starts]) / length

    c_turn = csum(feat.dheading)
    head_min = np.full(len(starts), np.inf)
    for j in range(int(length.max()) if len(starts) else 0):
        idx = np.minimum(starts + j, goals)
        head_min = np.minimum(head_min, feat.head[idx])
    return dict(
        upright=share(feat.upright), backward=share(feat.backward), forward=share(feat.forward),
        head_min=head_min, head_first=feat.head[starts], head_last=feat.head[goals],
        upright_first=feat.upright[starts], upright_last=feat.upright[goals],
        turn=c_turn[goals] - c_turn[starts],  # sum of dheading[start .. goal-1]
    )


def label_windows(feat: StepFeatures, starts: np.ndarray, goals: np.ndarray, k: int | None = None) -> SegmentLabels:
    """Scores and labels of windows [start, goal] from per-step features. With ``k``, windows cut
    by a trajectory end to fewer than ``min_window * k`` steps carry no label (their score stays)."""
    th = THRESHOLDS
    w = window_stats(feat, starts, goals)
    n = len(starts)
    scores = np.zeros((n, len(LABELS)))
    labels = np.zeros((n, len(LABELS)), bool)
    walk_ok = w["upright"] >= th["walk_upright"]
    for name, key in (("backward-walk", "backward"), ("forward-walk", "forward")):
        j = LABELS.index(name)
        scores[:, j] = np.where(walk_ok, w[key], 0.0)
        labels[:, j] = scores[:, j] >= th["walk_share"]
    low = w["head_min"] < behaviours.FALLEN_HEAD
    j = LABELS.index("stand-up")
    scores[:, j] = np.where(low & w["upright_last"], w["head_last"] - w["head_min"], 0.0)
    labels[:, j] = scores[:, j] >= th["standup_rise"]
    j = LABELS.index("fall")
    scores[:, j] = np.where(low & w["upright_first"], w["head_first"] - w["head_min"], 0.0)
    labels[:, j] = scores[:, j] >= th["fall_drop"]
    turn_ok = w["upright"] >= th["turn_upright"]
    for name, sign in (("turn-left", 1.0), ("turn-right", -1.0)):
        j = LABELS.index(name)
        scores[:, j] = np.where(turn_ok, np.maximum(sign * w["turn"], 0.0), 0.0)
        labels[:, j] = scores[:, j] >= th["turn_angle"]
    if k is not None:
        labels &= ((np.asarray(goals) - np.asarray(starts)) >= th["min_window"] * k)[:, None]
    return SegmentLabels(np.asarray(starts), np.asarray(goals), scores, labels)


def label_segments(data: dict, index) -> SegmentLabels:
    """Label every segment of a :class:`probe.data.segments.SegmentIndex` (window t .. t + k)."""
    if "qpos" not in data or "qvel" not in data:
        raise ProbeError("the dataset has no qpos/qvel: behaviour labels need them (OGBench files with add_info)")
    if data["qpos"].shape[1] < 7:
        raise ProbeError(f"qpos has {data['qpos'].shape[1]} columns: "
                         "behaviour labels need a humanoid (free root joint)")
    feat = step_features(data["qpos"], data["qvel"], index.end_of)
    starts = index.starts
    return label_windows(feat, starts, index.goal_indices(starts, index.k), index.k)


def best_of_label(seg: SegmentLabels, name: str) -> int:
    """Row of the segment that fits a label best (ties: the longer window, then the earlier row);
    ProbeError (with all counts) when none has it."""
    j = seg.column(name)
    if not seg.labels[:, j].any():
        counts = ", ".join(f"{k}: {v}" for k, v in seg.counts().items())
        raise ProbeError(f"no segment is labelled {name!r} (segments per label: {counts}); "
                         "pick another behaviour or a segment by hand with index:T")
    masked = np.where(seg.labels[:, j], seg.scores[:, j], -np.inf)
    length = seg.goals - seg.starts
    return int(np.lexsort((np.arange(len(masked)), -length, -masked))[0])
