"""The paper's reward table (table tab:rl_params, 'Reward Weights') as named terms, one per row.

Each term is `RewardTerm(name, func, weight, params)`: `func(state, **params)` is pure over a
batched `RewardState` (leading axis: envs) and returns one value per env; the weight is the
table's, read from `Params().rl.rewards` under the same name (never re-typed here). As in Isaac
Lab's RewardManager, each weighted term is multiplied by the policy step dt, so a term's sum
over an episode is its time integral and the weights do not depend on the control rate.

Our choices where the paper names a term but not its formula (stated per function):
upright = -g_z of the projected gravity (cos roll cos pitch: 1 level, 0 on the side); foot
contact force = the excess of each tire's contact force magnitude over a threshold (impacts,
not the weight the tires carry); non-foot contact = the number of robot bodies other than the
wheels touching the floor; the tracking kernels exp(-err^2 / sigma^2), Isaac Lab's form.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any, Callable, Mapping

import numpy as np

from controller.params import RewardWeights
from controller.robot.legs import N_LEG

# Diagonal pairs (SDK leg index): FR <-> RL, FL <-> RR; each pairs a right leg with a left one.
DIAGONALS = ((0, 3), (1, 2))
# Joint signs that mirror a right leg's pose onto a left leg: the hip abduction axes of both
# sides point forward, so mirrored hips have opposite angles; thighs and calves are equal.
MIRROR = np.array([-1.0, 1.0, 1.0])


@dataclass(frozen=True)
class RewardState:
    """What the reward terms read, one row per env (SDK joint order for the legs)."""

    command: np.ndarray  # (B, 3) commanded [a_x, M_psi, M_theta]
    delivered: np.ndarray  # (B, 3) delivered (controller.sysid.delivered)
    gravity_b: np.ndarray  # (B, 3) unit gravity direction in the trunk frame
    lin_vel_b: np.ndarray  # (B, 3) trunk linear velocity, trunk frame [m/s]
    ang_vel_b: np.ndarray  # (B, 3) trunk angular velocity, trunk frame [rad/s]
    leg_q: np.ndarray  # (B, 12) leg joint positions [rad]
    leg_qd: np.ndarray  # (B, 12) leg joint velocities [rad/s]
    leg_tau: np.ndarray  # (B, 12) leg joint torques [N m]
    action: np.ndarray  # (B, 16) this step's action (after the clip)
    last_action: np.ndarray  # (B, 16) the previous step's
    non_foot_contacts: np.ndarray  # (B,) robot bodies other than wheels touching the floor
    foot_force: np.ndarray  # (B, 4) contact force magnitude on each tire [N]


# --------------------------------------------------------------------------- term functions


def command_tracking(s: RewardState, index: int, sigma: float) -> np.ndarray:
    """exp(-(delivered - commanded)^2 / sigma^2) of one input: 1 when delivered exactly."""
    err = s.delivered[:, index] - s.command[:, index]
    return np.exp(-np.square(err) / sigma**2)


def upright(s: RewardState) -> np.ndarray:
    """-g_z in the trunk frame = cos(roll) cos(pitch)."""
    return -s.gravity_b[:, 2]


def lin_vel_z(s: RewardState) -> np.ndarray:
    """v_z^2, trunk frame."""
    return np.square(s.lin_vel_b[:, 2])


def ang_vel_xy(s: RewardState) -> np.ndarray:
    """omega_x^2 + omega_y^2 (roll and pitch rates), trunk frame."""
    return np.sum(np.square(s.ang_vel_b[:, :2]), axis=1)


def leg_torques_l2(s: RewardState) -> np.ndarray:
    return np.sum(np.square(s.leg_tau), axis=1)


def leg_power(s: RewardState) -> np.ndarray:
    """Mechanical power |tau qd| summed over the 12 leg joints [W]."""
    return np.sum(np.abs(s.leg_tau * s.leg_qd), axis=1)


def diagonal_symmetry(s: RewardState) -> np.ndarray:
    """Sum of squared differences between diagonal legs' joint positions (right leg mirrored)."""
    q = s.leg_q.reshape(-1, N_LEG // 3, 3)
    return sum(np.sum(np.square(MIRROR * q[:, a] - q[:, b]), axis=1) for a, b in DIAGONALS)


def action_rate_l2(s: RewardState) -> np.ndarray:
    return np.sum(np.square(s.action - s.last_action), axis=1)


def non_foot_contact(s: RewardState) -> np.ndarray:
    return np.asarray(s.non_foot_contacts, dtype=float)


def foot_contact_force(s: RewardState, threshold: float) -> np.ndarray:
    """Sum over the tires of max(|F| - threshold, 0) [N]."""
    return np.sum(np.maximum(s.foot_force - threshold, 0.0), axis=1)


# --------------------------------------------------------------------------- terms


@dataclass(frozen=True)
class RewardTerm:
    name: str
    func: Callable[..., np.ndarray]
    weight: float
    params: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    def __call__(self, state: RewardState) -> np.ndarray:
        return self.func(state, **self.params)


def reward_terms(weights: RewardWeights, sigma, foot_force_threshold_n: float) -> tuple[RewardTerm, ...]:
    """One term per row of the paper's table, named and weighted as in `weights`; sigma (3,) are
    the tracking kernels' widths (EnvConfig.sigma), the threshold EnvConfig's."""
    how: dict[str, tuple[Callable, dict]] = {
        "a_x_tracking": (command_tracking, {"index": 0, "sigma": float(sigma[0])}),
        "m_psi_tracking": (command_tracking, {"index": 1, "sigma": float(sigma[1])}),
        "m_theta_tracking": (command_tracking, {"index": 2, "sigma": float(sigma[2])}),
        "upright": (upright, {}),
        "lin_vel_z": (lin_vel_z, {}),
        "ang_vel_xy": (ang_vel_xy, {}),
        "leg_torques_l2": (leg_torques_l2, {}),
        "leg_power": (leg_power, {}),
        "diagonal_symmetry": (diagonal_symmetry, {}),
        "action_rate_l2": (action_rate_l2, {}),
        "non_foot_contact": (non_foot_contact, {}),
        "foot_contact_force": (foot_contact_force, {"threshold": float(foot_force_threshold_n)}),
    }
    rows = [f.name for f in fields(weights)]
    missing = sorted(set(rows) - set(how))
    if missing:  # a new table row needs its formula here
        raise ValueError(f"no reward function for table row(s) {', '.join(missing)}")
    return tuple(RewardTerm(n, how[n][0], float(getattr(weights, n)), MappingProxyType(how[n][1])) for n in rows)


def total_reward(terms, state: RewardState, dt: float) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(total (B,), {name: weighted term (B,)}): sum of weight * func * dt (Isaac Lab's scaling)."""
    per = {t.name: t.weight * t(state) * dt for t in terms}
    total = np.sum(np.stack(list(per.values())), axis=0) if per else np.zeros(len(state.command))
    return total, per
