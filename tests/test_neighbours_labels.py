"""The segment labeller on hand-made qpos/qvel sequences (rigid humanoid, joints at zero)."""

from __future__ import annotations

import numpy as np
import pytest

from probe.analysis.neighbours import labels
from probe.core.errors import ProbeError
from probe.data import behaviours
from probe.data.segments import SegmentIndex

DT = 0.025
T = 41  # states per hand-made trajectory; k = T - 1 covers it whole
STAND_Z = 1.4  # torso height standing (head 1.59 m)
LIE_Z = 0.25  # torso height lying on the back (head 0.25 m)


def quat(yaw: float = 0.0, pitch: float = 0.0) -> np.ndarray:
    """wxyz quaternion of yaw about z, then pitch about the body y axis."""
    qz = np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
    qy = np.array([np.cos(pitch / 2), 0, np.sin(pitch / 2), 0])
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qy
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def trajectory(x, y, z, yaw, pitch=None) -> tuple[np.ndarray, np.ndarray]:
    """(qpos, qvel) of a rigid humanoid following the given root paths (arrays of length T)."""
    pitch = np.zeros(T) if pitch is None else pitch
    qpos = np.zeros((T, 28))
    qpos[:, 0], qpos[:, 1], qpos[:, 2] = x, y, z
    qpos[:, 3:7] = [quat(a, b) for a, b in zip(yaw, pitch)]
    qvel = np.zeros((T, 27))
    for j, p in enumerate((x, y, z)):
        qvel[:, j] = np.gradient(np.asarray(p, float), DT)
    qvel[:, 5] = np.gradient(np.unwrap(yaw), DT)  # yaw rate (body z = world z while upright)
    return qpos, qvel


def ramp(a, b, n0=0, n1=T):
    """Values a until step n0, linear to b at step n1, b after."""
    t = np.arange(T)
    return a + (b - a) * np.clip((t - n0) / max(n1 - n0, 1), 0, 1)


CASES = {
    "standing": trajectory(np.zeros(T), np.zeros(T), np.full(T, STAND_Z), np.zeros(T)),
    # heading +x, moving -x at 0.6 m/s
    "backward": trajectory(-0.6 * DT * np.arange(T), np.zeros(T), np.full(T, STAND_Z), np.zeros(T)),
    # heading +y, moving +y at 0.8 m/s
    "forward": trajectory(np.zeros(T), 0.8 * DT * np.arange(T), np.full(T, STAND_Z), np.full(T, np.pi / 2)),
    # too slow to count as moving (below MOVING_SPEED)
    "shuffle": trajectory(-0.1 * DT * np.arange(T), np.zeros(T), np.full(T, STAND_Z), np.zeros(T)),
    "stand-up": trajectory(np.zeros(T), np.zeros(T), ramp(LIE_Z, STAND_Z, 10, 30), np.zeros(T),
                           ramp(-np.pi / 2, 0.0, 10, 30)),
    "fall": trajectory(np.zeros(T), np.zeros(T), ramp(STAND_Z, LIE_Z, 10, 30), np.zeros(T),
                       ramp(0.0, -np.pi / 2, 10, 30)),
    "turn-left": trajectory(np.zeros(T), np.zeros(T), np.full(T, STAND_Z), ramp(0.0, 2.0)),
    "turn-right": trajectory(np.zeros(T), np.zeros(T), np.full(T, STAND_Z), ramp(0.0, -2.0)),
    # crosses +-pi: 150 deg -> 270 deg, a left turn of 120 deg
    "turn-left-wrap": trajectory(np.zeros(T), np.zeros(T), np.full(T, STAND_Z),
                                 np.angle(np.exp(1j * ramp(np.radians(150), np.radians(270))))),
    "lying": trajectory(np.zeros(T), np.zeros(T), np.full(T, LIE_Z), np.zeros(T), np.full(T, -np.pi / 2)),
}
EXPECTED = {
    "standing": set(), "backward": {"backward-walk"}, "forward": {"forward-walk"}, "shuffle": set(),
    "stand-up": {"stand-up"}, "fall": {"fall"}, "turn-left": {"turn-left"}, "turn-right": {"turn-right"},
    "turn-left-wrap": {"turn-left"}, "lying": set(),
}


def dataset(names) -> dict:
    """OGBench compact dict of the named cases, one trajectory each."""
    qpos = np.concatenate([CASES[n][0] for n in names])
    qvel = np.concatenate([CASES[n][1] for n in names])
    terminals = np.zeros(len(qpos))
    terminals[T - 1::T] = 1
    return {"observations": np.zeros((len(qpos), 3), np.float32), "actions": np.zeros((len(qpos), 2), np.float32),
            "terminals": terminals, "valids": 1.0 - terminals, "qpos": qpos, "qvel": qvel}


def test_hand_made_poses_have_the_features_we_meant():
    qpos = CASES["stand-up"][0]
    assert behaviours.head_height(qpos[:1])[0] == pytest.approx(LIE_Z, abs=1e-6)
    assert behaviours.head_height(qpos[-1:])[0] == pytest.approx(STAND_Z + behaviours.HEAD_OFFSET, abs=1e-6)
    assert behaviours.upright(qpos[-1:])[0] and behaviours.fallen(qpos[:1])[0]


@pytest.mark.parametrize("name", list(CASES))
def test_labeller_on_hand_made_sequences(name):
    data = dataset([name])
    index = SegmentIndex(data, T - 1, 1)
    seg = labels.label_segments(data, index)
    assert set(seg.names_at(0)) == EXPECTED[name], seg.scores_at(0)


def test_labels_by_trajectory_and_best_fit():
    names = list(CASES)
    data = dataset(names)
    index = SegmentIndex(data, T - 1, 1)
    seg = labels.label_segments(data, index)
    rows = {n: int(np.searchsorted(index.starts, i * T)) for i, n in enumerate(names)}
    for n, r in rows.items():
        assert set(seg.names_at(r)) == EXPECTED[n]
    # windows are cut at trajectory ends: no heading change leaks across the boundary
    assert labels.best_of_label(seg, "turn-right") == rows["turn-right"]
    assert labels.best_of_label(seg, "stand-up") == rows["stand-up"]
    counts = seg.counts()
    assert counts["fall"] >= 1 and sum(seg.base_rates().values()) > 0


def test_no_matching_segment_lists_the_counts():
    data = dataset(["standing", "forward"])
    seg = labels.label_segments(data, SegmentIndex(data, T - 1, 1))
    with pytest.raises(ProbeError, match=r"no segment is labelled 'stand-up'.*forward-walk: \d+"):
        labels.best_of_label(seg, "stand-up")
    with pytest.raises(ProbeError, match="unknown behaviour"):
        seg.column("moonwalk")


def test_thresholds_live_in_one_place():
    th = labels.THRESHOLDS
    assert set(th) == {"walk_share", "walk_upright", "standup_rise", "fall_drop", "turn_angle", "turn_upright",
                       "min_window"}
    slow = trajectory(-0.6 * DT * np.arange(T), np.zeros(T), np.full(T, STAND_Z), np.zeros(T))
    half = dataset(["standing"])
    half["qpos"], half["qvel"] = slow[0].copy(), slow[1].copy()
    half["qvel"][: T // 2, 0] = 0.0  # moving only in the second half: backward share ~0.5 < walk_share
    seg = labels.label_segments(half, SegmentIndex(half, T - 1, 1))
    assert seg.names_at(0) == [] and 0.4 < seg.scores_at(0)["backward-walk"] < th["walk_share"]


def test_windows_cut_short_by_a_trajectory_end_carry_no_label():
    data = dataset(["backward"])
    k = T - 1
    index = SegmentIndex(data, k, 1)
    seg = labels.label_segments(data, index)
    lengths = seg.goals - seg.starts
    walk = seg.column("backward-walk")
    assert seg.scores[-1, walk] == 1.0 and not seg.labels[-1, walk]  # a 1-step window moving backward
    assert (seg.labels[:, walk] == (lengths >= labels.THRESHOLDS["min_window"] * k)).all()
    assert labels.best_of_label(seg, "backward-walk") == 0  # equal scores: the longest window wins
