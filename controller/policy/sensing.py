"""The body-frame twist the policy observes (sec. Policy Architecture: linear and angular
velocity in the body frame), from whatever the plant measures; and the whole observation of a
plant, as the runner and the trainers that drive a plant build it."""

from __future__ import annotations

import math

import numpy as np

from controller.model import BETA, PSI_DOT, THETA_DOT, V
from controller.policy.observation import build_observation
from controller.policy.spec import PolicySpec


def rotate_into_body(quaternion, v_world) -> np.ndarray:
    """R(q)^T v: a world-frame vector in the frame of the body with orientation q (w, x, y, z)."""
    w, x, y, z = (float(c) for c in quaternion)
    n = math.sqrt(w * w + x * x + y * y + z * z) or 1.0
    w, x, y, z = w / n, x / n, y / n, z / n
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    return rot.T @ np.asarray(v_world, dtype=float)


def twist_from_state(z) -> tuple[np.ndarray, np.ndarray]:
    """The twist a body-level state z implies: (v, v tan(beta), 0) and (theta_dot, 0, psi_dot)
    (level trunk, no pitch: the heading frame stands in for the body frame)."""
    v = float(z[V])
    lin = np.array([v, v * math.tan(float(z[BETA])), 0.0])
    ang = np.array([float(z[THETA_DOT]), 0.0, float(z[PSI_DOT])])
    return lin, ang


def body_twist(plant) -> tuple[np.ndarray, np.ndarray]:
    """(lin_vel_b (3,), ang_vel_b (3,)): the plant's own body_velocity() where it has one
    (MuJoCo: exact; the robot: IMU gyro and mocap velocity), else derived from its state z."""
    measure = getattr(plant, "body_velocity", None)
    if measure is not None:
        lin, ang = measure()
        return np.asarray(lin, dtype=float), np.asarray(ang, dtype=float)
    return twist_from_state(plant.state)


def observe(plant, cmd, last_action, spec: PolicySpec) -> np.ndarray:
    """The 53-vector of this 50 Hz step: the plant's body twist and joint state, the command's
    [a_x, M_psi, M_theta] (a LowLevelCommand) and the previous action."""
    q, qd = plant.joint_state()
    lin, ang = body_twist(plant)
    command = np.array([cmd.a_x, cmd.m_psi, cmd.m_theta], dtype=float)
    return build_observation(lin, ang, command, q, qd, last_action, spec)
