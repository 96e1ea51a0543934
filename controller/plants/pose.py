"""The trunk's pose as motion capture reports it, turned into the MPC's state (pure functions).

z = [x, y, psi, psi_dot, theta, theta_dot, v, beta]: ZYX Euler angles of the trunk (psi made
continuous by the caller's last value, theta the roll about the forward axis, right-handed:
theta < 0 leans left), psi_dot and theta_dot the Euler angle rates from the body angular
velocity, v the forward speed in the horizontal heading frame, beta = atan2(v_lat, v_long).
"""

from __future__ import annotations

import math

import numpy as np


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def quat_to_euler(q) -> tuple[float, float, float]:
    """(roll, pitch, yaw) ZYX Euler angles of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def euler_to_quat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def trunk_state(position, quaternion, velocity_world, omega_body, psi_prev: float) -> np.ndarray:
    """z from a pose (position, quaternion w x y z), the world linear velocity and the body
    angular velocity; psi continues from psi_prev (within pi of it)."""
    roll, pitch, yaw = quat_to_euler(quaternion)
    psi = psi_prev + wrap(yaw - psi_prev)
    p, q, r = (float(w) for w in omega_body)
    sr, cr = math.sin(roll), math.cos(roll)
    cp = max(math.cos(pitch), 1e-6)
    psi_dot = (q * sr + r * cr) / cp
    theta_dot = p + (q * sr + r * cr) * math.tan(pitch)
    vx, vy = float(velocity_world[0]), float(velocity_world[1])
    v_long = math.cos(yaw) * vx + math.sin(yaw) * vy
    v_lat = -math.sin(yaw) * vx + math.cos(yaw) * vy
    beta = math.atan2(v_lat, v_long) if math.hypot(v_long, v_lat) > 0.05 else 0.0
    return np.array([float(position[0]), float(position[1]), psi, psi_dot, roll, theta_dot, v_long, beta])


def heading_lateral_accel(quaternion, specific_force_body, g: float = 9.81) -> float:
    """Lateral acceleration in the heading frame from an IMU's body-frame specific force."""
    w, x, y, z = (float(c) for c in quaternion)
    rot = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])
    a = rot @ np.asarray(specific_force_body, float) + np.array([0.0, 0.0, -g])
    _, _, yaw = quat_to_euler((w, x, y, z))
    return float(-math.sin(yaw) * a[0] + math.cos(yaw) * a[1])
