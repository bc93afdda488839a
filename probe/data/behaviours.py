"""Humanoid behaviour features from qpos/qvel, and dataset-level behaviour statistics.

Every feature is a plain function of ``qpos`` (T, 28) and ``qvel`` (T, 27) of OGBench's
humanoid, so a later segment labeller (backward-walk, forward-walk, stand-up, fall,
turn-left, turn-right) can reuse them. All thresholds live here, as module constants.

Conventions: the free root joint is the torso; the torso's forward axis is its body x
axis and its up axis its body z axis; the head is rigidly attached to the torso
(``HEAD_OFFSET`` above it). The COM velocity is the whole-body centre-of-mass velocity,
computed with MuJoCo's kinematics on the plain humanoid model.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import mujoco

# --- thresholds (one place) -------------------------------------------------------------
HEAD_OFFSET = 0.19  # m, head body above the torso body along the torso's z axis
UPRIGHT_HEAD = 1.2  # m, head height above which (with UPRIGHT_COS) the body is upright
UPRIGHT_COS = 0.8  # torso z axis . world z above this counts as upright
FALLEN_HEAD = 0.7  # m, head height below which the body is down (fall / lying)
MOVING_SPEED = 0.2  # m/s, horizontal COM speed above which the body is moving
BACKWARD_COS = -0.5  # heading . motion direction below this: walking backward
FORWARD_COS = 0.5  # heading . motion direction above this: walking forward


def quat_to_mat(quat: np.ndarray) -> np.ndarray:
    """(T, 4) MuJoCo wxyz quaternions -> (T, 3, 3) rotation matrices (body to world)."""
    q = quat / np.linalg.norm(quat, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def torso_up(qpos: np.ndarray) -> np.ndarray:
    """(T,) z component of the torso's up axis: 1 upright, 0 horizontal, -1 upside down."""
    return quat_to_mat(np.asarray(qpos, np.float64)[:, 3:7])[:, 2, 2]


def head_height(qpos: np.ndarray) -> np.ndarray:
    """(T,) head height above the floor (m)."""
    qpos = np.asarray(qpos, np.float64)
    return qpos[:, 2] + HEAD_OFFSET * quat_to_mat(qpos[:, 3:7])[:, 2, 2]


def heading_xy(qpos: np.ndarray) -> np.ndarray:
    """(T, 2) unit horizontal heading of the torso (its forward x axis projected on the floor)."""
    fwd = quat_to_mat(np.asarray(qpos, np.float64)[:, 3:7])[:, :2, 0]
    return fwd / (np.linalg.norm(fwd, axis=-1, keepdims=True) + 1e-9)


@functools.lru_cache(maxsize=1)
def _humanoid_model() -> mujoco.MjModel:
    # MuJoCo and OGBench's humanoid (~0.1 s, and GLFW): probe --help imports this module (the neighbour labels)
    import mujoco
    import ogbench.locomaze.humanoid as oh

    return mujoco.MjModel.from_xml_path(oh.HumanoidEnv.xml_file)


def com_velocity(qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """(T, 3) whole-body centre-of-mass velocity in the world frame (m/s)."""
    import mujoco  # not at import: probe --help imports this module (the neighbour labels)

    m = _humanoid_model()
    d = mujoco.MjData(m)
    qpos = np.asarray(qpos, np.float64)
    qvel = np.asarray(qvel, np.float64)
    out = np.empty((len(qpos), 3))
    for t in range(len(qpos)):
        d.qpos[:] = qpos[t]
        d.qvel[:] = qvel[t]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_comVel(m, d)
        mujoco.mj_subtreeVel(m, d)
        out[t] = d.subtree_linvel[1]
    return out


def upright(qpos: np.ndarray) -> np.ndarray:
    """(T,) bool: head high and torso vertical."""
    return (head_height(qpos) > UPRIGHT_HEAD) & (torso_up(qpos) > UPRIGHT_COS)


def fallen(qpos: np.ndarray) -> np.ndarray:
    """(T,) bool: head near the floor (lying or sitting)."""
    return head_height(qpos) < FALLEN_HEAD


def motion_alignment(qpos: np.ndarray, com_vel: np.ndarray) -> np.ndarray:
    """(T,) cosine between the torso heading and the horizontal COM velocity (0 when still)."""
    v = com_vel[:, :2]
    speed = np.linalg.norm(v, axis=-1)
    cos = np.sum(heading_xy(qpos) * v, axis=-1) / np.maximum(speed, 1e-9)
    return np.where(speed > MOVING_SPEED, cos, 0.0)


def walking_backward(qpos: np.ndarray, com_vel: np.ndarray) -> np.ndarray:
    """(T,) bool: upright, moving, torso heading against the direction of motion."""
    return upright(qpos) & (motion_alignment(qpos, com_vel) < BACKWARD_COS)


def walking_forward(qpos: np.ndarray, com_vel: np.ndarray) -> np.ndarray:
    """(T,) bool: upright, moving, torso heading along the direction of motion."""
    return upright(qpos) & (motion_alignment(qpos, com_vel) > FORWARD_COS)


def episode_starts(terminals: np.ndarray) -> np.ndarray:
    """(T,) bool: True at the first step of each trajectory (after a terminal)."""
    terminals = np.asarray(terminals, bool)
    starts = np.zeros(len(terminals), bool)
    if len(terminals):
        starts[0] = True
        starts[1:] = terminals[:-1]
    return starts


def posture_events(qpos: np.ndarray, terminals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) bool arrays (fall, getup): the step at which an upright body goes down, and at which a
    down body becomes upright. Hysteresis between ``FALLEN_HEAD`` and upright; it restarts at each
    trajectory start, so a body that starts in the air or lying and then stands counts as a get-up
    only if it was first seen down."""
    up, down = upright(qpos), fallen(qpos)
    starts = episode_starts(terminals)
    fall = np.zeros(len(up), bool)
    getup = np.zeros(len(up), bool)
    state = None  # None unknown, "up", "down"
    for t in range(len(up)):
        if starts[t]:
            state = None
        if up[t]:
            if state == "down":
                getup[t] = True
            state = "up"
        elif down[t]:
            if state == "up":
                fall[t] = True
            state = "down"
    return fall, getup


def behaviour_stats(qpos: np.ndarray, qvel: np.ndarray, terminals: np.ndarray) -> dict:
    """Dataset-level behaviour statistics, all from qpos/qvel; plain floats and ints.

    Keys: ``transitions``, ``trajectories``, ``upright_share`` (share of steps upright),
    ``fallen_share`` (share with the head below ``FALLEN_HEAD``), ``mean_com_speed``
    (horizontal COM speed, m/s, all steps), ``mean_upright_com_speed``, ``falls``, ``getups``,
    ``backward_share`` / ``forward_share`` (share of all steps upright, moving faster than
    ``MOVING_SPEED``, with the torso heading against / along the direction of motion).
    """
    qpos = np.asarray(qpos)
    n = len(qpos)
    if n == 0:
        return dict(transitions=0, trajectories=0)
    vel = com_velocity(qpos, qvel)
    speed = np.linalg.norm(vel[:, :2], axis=-1)
    up = upright(qpos)
    fall, getup = posture_events(qpos, terminals)
    return dict(
        transitions=int(n),
        trajectories=int(episode_starts(terminals).sum()),
        upright_share=float(up.mean()),
        fallen_share=float(fallen(qpos).mean()),
        mean_com_speed=float(speed.mean()),
        mean_upright_com_speed=float(speed[up].mean()) if up.any() else 0.0,
        falls=int(fall.sum()),
        getups=int(getup.sum()),
        backward_share=float(walking_backward(qpos, vel).mean()),
        forward_share=float(walking_forward(qpos, vel).mean()),
    )
