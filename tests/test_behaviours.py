"""Behaviour features and statistics on hand-made humanoid qpos/qvel sequences."""

import numpy as np
import pytest

from probe.data import behaviours as B

T = 40
DT = 0.025


def _quat_axis_angle(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def _sequence(z, quat, vel_xy=(0.0, 0.0), n=T):
    """n frames of a rigid humanoid (joints at 0) at height z, orientation quat, moving at vel_xy."""
    qpos = np.zeros((n, 28))
    qvel = np.zeros((n, 27))
    qpos[:, 2] = z
    qpos[:, 3:7] = quat
    qpos[:, 0] = vel_xy[0] * DT * np.arange(n)
    qpos[:, 1] = vel_xy[1] * DT * np.arange(n)
    qvel[:, 0:2] = vel_xy
    return qpos, qvel


def _terminals(n):
    t = np.zeros(n, bool)
    t[-1] = True
    return t


STANDING_Z = 1.3  # torso height of the standing humanoid: head at 1.49 m
IDENTITY = np.array([1.0, 0, 0, 0])
LYING = _quat_axis_angle([0, 1, 0], np.pi / 2)  # torso horizontal


def test_standing_still():
    qpos, qvel = _sequence(STANDING_Z, IDENTITY)
    s = B.behaviour_stats(qpos, qvel, _terminals(T))
    assert s["upright_share"] == 1.0 and s["fallen_share"] == 0.0
    assert s["mean_com_speed"] == pytest.approx(0.0, abs=1e-9)
    assert s["falls"] == 0 and s["getups"] == 0
    assert s["backward_share"] == 0.0 and s["forward_share"] == 0.0
    assert s["transitions"] == T and s["trajectories"] == 1
    assert all(isinstance(v, (int, float)) for v in s.values())


def test_walking_backward():
    # Facing +x (identity orientation), moving towards -x.
    qpos, qvel = _sequence(STANDING_Z, IDENTITY, vel_xy=(-0.6, 0.0))
    s = B.behaviour_stats(qpos, qvel, _terminals(T))
    assert s["backward_share"] == 1.0 and s["forward_share"] == 0.0
    assert s["upright_share"] == 1.0
    assert s["mean_com_speed"] == pytest.approx(0.6, abs=1e-6)


def test_walking_forward_after_turning():
    # Turned to face +y and moving along +y: forward, whatever the world direction.
    quat = _quat_axis_angle([0, 0, 1], np.pi / 2)
    qpos, qvel = _sequence(STANDING_Z, quat, vel_xy=(0.0, 0.8))
    s = B.behaviour_stats(qpos, qvel, _terminals(T))
    assert s["forward_share"] == 1.0 and s["backward_share"] == 0.0
    assert B.heading_xy(qpos)[0] == pytest.approx([0.0, 1.0], abs=1e-6)


def test_lying_down():
    # Sliding while lying is neither forward nor backward walking.
    qpos, qvel = _sequence(0.1, LYING, vel_xy=(0.5, 0.0))
    s = B.behaviour_stats(qpos, qvel, _terminals(T))
    assert s["upright_share"] == 0.0 and s["fallen_share"] == 1.0
    assert s["backward_share"] == 0.0 and s["forward_share"] == 0.0
    assert s["mean_com_speed"] == pytest.approx(0.5, abs=1e-6)
    assert s["falls"] == 0 and s["getups"] == 0
    assert B.head_height(qpos)[0] == pytest.approx(0.1, abs=1e-9)
    assert B.torso_up(qpos)[0] == pytest.approx(0.0, abs=1e-9)


def test_fall_and_getup_counted_per_trajectory():
    stand = _sequence(STANDING_Z, IDENTITY, n=10)
    lie = _sequence(0.1, LYING, n=10)
    qpos = np.concatenate([stand[0], lie[0], stand[0], lie[0]])
    qvel = np.concatenate([stand[1], lie[1], stand[1], lie[1]])
    one = B.behaviour_stats(qpos, qvel, _terminals(40))
    assert one["falls"] == 2 and one["getups"] == 1
    # Split into two trajectories (stand, lie) + (stand, lie): the lie -> stand across the
    # boundary is not a get-up, since posture tracking restarts at each trajectory.
    terminals = np.zeros(40, bool)
    terminals[[19, 39]] = True
    two = B.behaviour_stats(qpos, qvel, terminals)
    assert two["trajectories"] == 2
    assert two["falls"] == 2 and two["getups"] == 0
    # Lying then standing at a trajectory start is a get-up.
    starts_down = B.behaviour_stats(np.concatenate([lie[0], stand[0]]), np.concatenate([lie[1], stand[1]]),
                                    _terminals(20))
    assert starts_down["getups"] == 1 and starts_down["falls"] == 0


def test_com_velocity_includes_joint_motion():
    # Only the joints move (root at rest): the COM still moves, so it is not the root velocity.
    qpos, qvel = _sequence(STANDING_Z, IDENTITY, n=1)
    qvel[:, 6:] = 2.0
    v = B.com_velocity(qpos, qvel)
    assert np.linalg.norm(v) > 0.05
