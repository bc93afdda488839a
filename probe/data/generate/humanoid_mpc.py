"""Predictive-sampling MPC for OGBench's humanoid, rolled out with ``mujoco.rollout``.

The planner optimises linear-spline controls over a short horizon on a *planning copy*
of the env's own model (same XML, walls included) with a coarser timestep. Costs are
computed from sensors added to that copy (head, feet, torso and pelvis frames, centre of
mass), so one ``mujoco.rollout`` call returns everything the cost needs.

Two modes share one cost with different weights:

* ``walk``: stay tall and upright, keep the capture point over the feet, move the COM at
  a commanded world velocity, and face along (+1) or against (-1) that velocity;
* ``getup``: stand up and stay still, ignoring the velocity and facing terms.
"""

from __future__ import annotations

import dataclasses

import mujoco
import mujoco.rollout
import numpy as np

from probe.data.generate.exact import norm2

FULL_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS

# Sensor layout of the planning model: (name, type, body). Each is 3 numbers.
_SENSORS = [
    ("head_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "head"),
    ("torso_z", mujoco.mjtSensor.mjSENS_FRAMEZAXIS, "torso"),
    ("pelvis_z", mujoco.mjtSensor.mjSENS_FRAMEZAXIS, "pelvis"),
    ("torso_x", mujoco.mjtSensor.mjSENS_FRAMEXAXIS, "torso"),
    ("pelvis_x", mujoco.mjtSensor.mjSENS_FRAMEXAXIS, "pelvis"),
    ("com_pos", mujoco.mjtSensor.mjSENS_SUBTREECOM, "torso"),
    ("com_vel", mujoco.mjtSensor.mjSENS_SUBTREELINVEL, "torso"),
    ("lfoot_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "left_foot"),
    ("rfoot_pos", mujoco.mjtSensor.mjSENS_FRAMEPOS, "right_foot"),
    ("lfoot_vel", mujoco.mjtSensor.mjSENS_FRAMELINVEL, "left_foot"),
    ("rfoot_vel", mujoco.mjtSensor.mjSENS_FRAMELINVEL, "right_foot"),
]
_IDX = {name: slice(3 * i, 3 * i + 3) for i, (name, _, _) in enumerate(_SENSORS)}

# Mode switching thresholds on head height (m) and torso uprightness (z-axis . e_z).
GETUP_BELOW_HEAD = 1.1
WALK_ABOVE_HEAD = 1.35
WALK_ABOVE_UPRIGHT = 0.9


@dataclasses.dataclass
class PlannerConfig:
    """Every knob of the planner; recorded verbatim in the dataset metadata."""

    horizon: int = 24  # actions (0.6 s at the env's 0.025 s per action)
    knots: int = 4
    samples: int = 64
    iterations: int = 2
    knot_noise: float = 0.3
    plan_timestep: float = 0.0125
    substeps: int = 2  # planning steps per env action
    replan_every: int = 2  # env actions between replans (the plan is shifted in between)
    warm_samples: int | None = None  # samples once warm (None: same as `samples`)
    head_target: float = 1.4
    w_height: float = 100.0
    w_upright: float = 20.0
    w_balance: float = 20.0
    w_velocity: float = 10.0
    w_feet: float = 2.0
    w_facing: float = 4.0
    w_control: float = 0.1
    getup_w_height: float = 100.0
    getup_w_balance: float = 30.0
    getup_w_velocity: float = 5.0


def build_planning_model(xml_path: str, cfg: PlannerConfig) -> mujoco.MjModel:
    """Compile the env's XML with the planner's timestep and sensors (the env's own sensors removed)."""
    spec = mujoco.MjSpec.from_file(xml_path)
    for s in list(spec.sensors):
        spec.delete(s)
    spec.option.timestep = cfg.plan_timestep
    for name, typ, body in _SENSORS:
        subtree = typ in (mujoco.mjtSensor.mjSENS_SUBTREECOM, mujoco.mjtSensor.mjSENS_SUBTREELINVEL)
        objtype = mujoco.mjtObj.mjOBJ_BODY if subtree else mujoco.mjtObj.mjOBJ_XBODY
        spec.add_sensor(name=name, type=typ, objtype=objtype, objname=body)
    return spec.compile()


def trajectory_cost(sens: np.ndarray, ctrl: np.ndarray, cmd_vel: np.ndarray, facing: float,
                    mode: str, cfg: PlannerConfig) -> np.ndarray:
    """Total cost of each rollout: ``sens`` (B, S, nsens) sensors, ``ctrl`` (B, H, nu) actions."""
    g = lambda k: sens[..., _IDX[k]]  # noqa: E731
    head, com, comv = g("head_pos"), g("com_pos"), g("com_vel")
    lf, rf = g("lfoot_pos"), g("rfoot_pos")
    feet_z = 0.5 * (lf[..., 2] + rf[..., 2])
    height = np.maximum(0.0, cfg.head_target - (head[..., 2] - feet_z)) ** 2
    upright = (1.0 - g("torso_z")[..., 2]) ** 2 + (1.0 - g("pelvis_z")[..., 2]) ** 2
    capture = com[..., :2] + 0.2 * comv[..., :2]
    mid_foot = 0.5 * (lf[..., :2] + rf[..., :2])
    balance = np.sum((capture - mid_foot) ** 2, axis=-1)
    control = np.sum(ctrl**2, axis=-1).mean(axis=-1)
    if mode == "getup":
        vel = np.sum(comv[..., :2] ** 2, axis=-1)
        per_step = (cfg.getup_w_height * height + cfg.w_upright * upright
                    + cfg.getup_w_balance * balance + cfg.getup_w_velocity * vel)
        return per_step.mean(axis=-1) + cfg.w_control * control
    vel = np.sum((comv[..., :2] - cmd_vel) ** 2, axis=-1)
    feet_v = 0.5 * (g("lfoot_vel")[..., :2] + g("rfoot_vel")[..., :2])
    feet = np.sum((feet_v - comv[..., :2]) ** 2, axis=-1)
    heading = g("torso_x")[..., :2] + g("pelvis_x")[..., :2]
    # sqrt of a sum of squares, as np.linalg.norm(axis=-1) computes it (elementwise ufuncs: exact on every CPU)
    heading = heading / (np.sqrt(np.sum(heading * heading, axis=-1, keepdims=True)) + 1e-6)
    speed = norm2(cmd_vel[0], cmd_vel[1])  # np.linalg.norm of a 1-D vector is BLAS ddot, whose rounding is the CPU's
    direction = cmd_vel / speed if speed > 1e-6 else np.zeros(2)
    face = (np.sum(heading * direction, axis=-1) - facing) ** 2 if speed > 1e-6 else 0.0
    per_step = (cfg.w_height * height + cfg.w_upright * upright + cfg.w_balance * balance
                + cfg.w_velocity * vel + cfg.w_feet * feet + cfg.w_facing * face)
    return per_step.mean(axis=-1) + cfg.w_control * control


class MPCPlanner:
    """Predictive sampling over linear-spline controls, warm-started by shifting the last plan."""

    def __init__(self, xml_path: str, cfg: PlannerConfig, rng: np.random.Generator):
        """Build the planning model from the env's XML; ``rng`` draws the knot noise."""
        self.cfg = cfg
        self.rng = rng
        self.model = build_planning_model(xml_path, cfg)
        self.data = mujoco.MjData(self.model)
        self.nu = self.model.nu
        self.knot_t = np.linspace(0.0, cfg.horizon - 1, cfg.knots)
        self.state = np.empty(mujoco.mj_stateSize(self.model, FULL_STATE))
        self.reset()

    def reset(self) -> None:
        """Forget the plan (start of an episode)."""
        self.knots = np.zeros((self.cfg.knots, self.nu))
        self.plan = np.zeros((self.cfg.horizon, self.nu))
        self.warm = False
        self.steps_since_plan = 0

    def _controls(self, knots: np.ndarray) -> np.ndarray:
        """(B, K, nu) knots -> (B, horizon, nu) actions by linear interpolation in time."""
        t = np.arange(self.cfg.horizon)
        seg = np.clip(np.searchsorted(self.knot_t, t, side="right") - 1, 0, self.cfg.knots - 2)
        w = ((t - self.knot_t[seg]) / (self.knot_t[seg + 1] - self.knot_t[seg]))[None, :, None]
        return (1 - w) * knots[:, seg] + w * knots[:, seg + 1]

    def _shift(self, n: int) -> None:
        """Move the plan n actions forward in time (knots re-sampled from the old spline)."""
        t_new = np.minimum(self.knot_t + n, self.cfg.horizon - 1)
        old = self._controls(self.knots[None])[0]
        idx = np.arange(self.cfg.horizon)
        self.knots = np.stack([np.interp(t_new, idx, old[:, j]) for j in range(self.nu)], axis=1)

    def act(self, env_model: mujoco.MjModel, env_data: mujoco.MjData, cmd_vel: np.ndarray,
            facing: float, mode: str) -> np.ndarray:
        """Return the planned action for the env's current state (replanning when due)."""
        cfg = self.cfg
        if self.warm and self.steps_since_plan < cfg.replan_every:
            self.steps_since_plan += 1
            return self.plan[self.steps_since_plan - 1].copy()
        if self.warm:
            self._shift(self.steps_since_plan)
        mujoco.mj_getState(env_model, env_data, self.state, FULL_STATE)
        n = cfg.warm_samples if (self.warm and cfg.warm_samples) else cfg.samples
        best = self.knots
        best_cost = None
        for _ in range(cfg.iterations):
            noise = self.rng.normal(0.0, cfg.knot_noise, (n, cfg.knots, self.nu))
            noise[0] = 0.0  # keep the incumbent
            cand = np.clip(best[None] + noise, -1.0, 1.0)
            ctrl = self._controls(cand)
            sim_ctrl = np.repeat(ctrl, cfg.substeps, axis=1)
            _, sens = mujoco.rollout.rollout(self.model, self.data, self.state[None], sim_ctrl)
            cost = trajectory_cost(sens, ctrl, cmd_vel, facing, mode, cfg)
            i = int(np.argmin(cost))
            best, best_cost = cand[i], cost[i]
        self.knots = best
        self.plan = self._controls(best[None])[0]
        self.last_cost = float(best_cost)
        self.warm = True
        self.steps_since_plan = 1
        return self.plan[0].copy()
