"""The model-based low level as the policy's teacher (behaviour cloning, DAgger).

Each training env gets its own ModelBasedLowLevel (it keeps integrators and filters per robot)
run on the env's plant view with the command the MPC would give. `PlanCommands` makes that
command as the loop does rather than per step (the env's teacher_command predicts from the
measured state at every 50 Hz step, which leaves the speed target only target_lead_s ahead of
the measured speed: on the MuJoCo sweep (controller/rl/evaluate.py) that delivered a_x with a
gain of 0.48 against 0.63 with a plan): a plan of the paper's model from the measured state
every MPC step (10 Hz) under the env's u, read target_lead_s ahead of now. Its lean target
balances eq. (roll) under the commanded M_theta, m h (g sin theta + a_y cos theta) = M_theta
(theta* of eq. thetastar when M_theta = 0), so the teacher also answers M_theta, which a lean
to theta* alone ignores.
Its JointTargets become the policy's action by inverting the spec's action map
(controller/policy/action.py): a_leg = (q_des - default) / leg_scale, a_wheel = qd_des / wheel_scale,
in the policy's joint order, clipped to +-clip, so action_to_joint(a) gives the teacher's targets
back whenever they lie inside the clip.
"""

from __future__ import annotations

import numpy as np

from controller.lowlevel.command import LowLevelCommand
from controller.lowlevel.model_based import ModelBasedLowLevel
from controller.model import PSI_DOT, V, discrete_step
from controller.params import Params, VehicleParams, with_overrides
from controller.policy.spec import ACTION_DIM, PolicySpec
from controller.robot.legs import JointTargets, N_LEG


def action_from_targets(q_des, qd_des, spec: PolicySpec) -> np.ndarray:
    """(..., 16) policy action of leg targets q_des (..., 12) and velocities qd_des (..., 16), SDK
    order: the inverse of action_to_joint (eq. PD's targets, sec. Policy Architecture)."""
    q_des = np.asarray(q_des, dtype=float)
    qd_des = np.asarray(qd_des, dtype=float)
    s = spec.action
    a = np.zeros(np.broadcast_shapes(q_des.shape[:-1], qd_des.shape[:-1]) + (ACTION_DIM,))
    a[..., spec.leg_slots] = (q_des[..., spec.sdk_of_leg] - spec.default_angles_array) / s.leg_scale
    a[..., spec.wheel_slots] = qd_des[..., spec.sdk_of_joint[spec.wheel_slots]] / s.wheel_scale
    return np.clip(a, -s.clip, s.clip)


def teacher_action(targets: JointTargets, spec: PolicySpec) -> np.ndarray:
    """(16,) policy action of one set of JointTargets."""
    return action_from_targets(targets.q_des, targets.qd_des, spec)


def check_gains(kp, kd, spec: PolicySpec) -> None:
    """The teacher's gains must be the spec's: the action carries targets, not gains, so a
    student with other gains would not reproduce the teacher's torques."""
    back = spec.policy_of_sdk
    kp_s = np.asarray(spec.pd.kp, dtype=float)[back]
    kd_s = np.asarray(spec.pd.kd, dtype=float)[back]
    kp_t = np.asarray(kp, dtype=float).copy()
    kp_t[N_LEG:] = 0.0  # wheels: velocity control, the PD ignores their kp
    kp_s = kp_s.copy()
    kp_s[N_LEG:] = 0.0
    if not (np.allclose(kp_t, kp_s) and np.allclose(kd, kd_s)):
        raise ValueError("the teacher's PD gains differ from the policy spec's: build the spec with "
                         "controller.policy.spec.default_spec(params) of the same params")


def roll_balance_lean(m_theta, a_y, p: VehicleParams):
    """Lean theta at which eq. (roll) balances M_theta: m h (g sin theta + a_y cos theta) = M_theta,
    i.e. sqrt(g^2 + a_y^2) sin(theta + atan2(a_y, g)) = M_theta / (m h); theta* at M_theta = 0."""
    m_theta, a_y = np.asarray(m_theta, dtype=float), np.asarray(a_y, dtype=float)
    amp = np.hypot(p.g, a_y)
    return np.arcsin(np.clip(m_theta / (p.m * p.h * amp), -1.0, 1.0)) - np.arctan2(a_y, p.g)


class PlanCommands:
    """The loop's command for every env: u with the targets of a 10 Hz plan (see the module doc)."""

    def __init__(self, env, params: Params):
        self.env, self.params = env, params
        n = env.num_envs
        self.replan = max(1, int(round(params.mpc.dt / env.dt)))
        pp = params.plant
        self.lead = pp.target_lead_s if pp.targets == "interpolated" and pp.target_lead_s > 0 else params.mpc.dt
        self.z_plan = np.zeros((n, 8))
        self.u_plan = np.full((n, 3), np.nan)
        self.k = np.zeros(n, dtype=int)
        self.reset()

    def reset(self, ids=None) -> None:
        ids = slice(None) if ids is None else np.asarray(ids, dtype=int).ravel()
        self.u_plan[ids] = np.nan  # replan at the next call

    def commands(self) -> list[LowLevelCommand]:
        env, p = self.env, self.params
        u = np.asarray(env.command, dtype=float)
        new = (self.k >= self.replan) | np.any(u != self.u_plan, axis=1)
        self.z_plan[new] = env.meas.z[new]
        self.u_plan[new] = u[new]
        self.k[new] = 0
        # the paper's model, batched over envs (its functions index z[i]: states as columns)
        horizon = self.k * env.dt + self.lead
        z_next = np.asarray(discrete_step(self.z_plan.T, u.T, p.vehicle, horizon, p.mpc.scheme)).T
        self.k += 1
        lean = roll_balance_lean(u[:, 2], z_next[:, V] * z_next[:, PSI_DOT], p.vehicle)
        return [LowLevelCommand(a_x=float(u[i, 0]), m_psi=float(u[i, 1]), m_theta=float(u[i, 2]),
                                lean_target=float(lean[i]), v_target=float(z_next[i, V]),
                                psi_dot_target=float(z_next[i, PSI_DOT])) for i in range(len(u))]


class Teacher:
    """One ModelBasedLowLevel per env; act() -> (num_envs, 16) policy actions for the env's
    current state. Call reset(ids) for the envs the env has just reset. leg_integral False
    turns the low level's leg-joint integral and warp loop off (hidden state, see BCConfig)."""

    def __init__(self, env, params: Params, spec: PolicySpec, leg_integral: bool = True):
        self.env = env
        self.spec = spec
        if not leg_integral:  # see BCConfig.teacher_leg_integral
            params = with_overrides(params, {"model_based": {"leg_ki": 0.0, "warp_ki": 0.0}})
        self.lows = [ModelBasedLowLevel(params, env.robot.geometry, env.robot.tau_max) for _ in range(env.num_envs)]
        check_gains(self.lows[0].kp, self.lows[0].kd, spec)
        self.plan = PlanCommands(env, params)
        self.last_targets: list[JointTargets | None] = [None] * env.num_envs

    def reset(self, ids=None) -> None:
        for i in range(len(self.lows)) if ids is None else np.asarray(ids, dtype=int).ravel():
            self.lows[int(i)].reset()
        self.plan.reset(ids)

    def act(self) -> np.ndarray:
        out = np.empty((len(self.lows), ACTION_DIM))
        env = self.env
        for i, (low, cmd) in enumerate(zip(self.lows, self.plan.commands())):
            t = low.update(cmd, env.plant_view(i))
            self.last_targets[i] = t
            out[i] = teacher_action(t, self.spec)
        return out
