"""The command a robot actually delivered, read off its measured motion through the MPC's own
model (controller/model.py, sec. Dynamics): the inverse of eqs. (kin) for v, (psi) and (roll).

With z = [x, y, psi, psi_dot, theta, theta_dot, v, beta] sampled every dt:

    a_x     = dv/dt                                                        (eq. kin: v_dot = a_x)
    M_psi   = I_z psi_ddot - (L_f F_yf - L_r F_yr)                         (eq. psi)
            = I_z (psi_ddot - a21(v) beta - a22(v) psi_dot)                 (linear tires, eqs. slip)
    M_theta = I_x theta_ddot + m g h sin(theta) + m a_y h cos(theta)       (eq. roll)

evaluated at the measured (v, beta, psi_dot, theta) and lateral acceleration a_y. The paper's
vehicle table (params.vehicle) is the model, whatever robot moved: "delivered" means what the
MPC's model would have needed to produce the motion, so an ideal low level delivers u exactly
and the identified gains of sec. MPC Gain Tuning are delivered / commanded.

`delivered_command` takes central differences around z (identification from logged 50 Hz
samples); `delivered_step` one-sided differences over the last step, evaluated at the step's
midpoint (both second-order accurate at their point in time), as the training env has them.
Everything is batched over leading axes.
"""

from __future__ import annotations

import numpy as np

from controller.model import BETA, PSI_DOT, THETA, THETA_DOT, V, lateral_rates, roll_accel
from controller.params import VehicleParams


def _invert(v, beta, psi_dot, theta, a_y, v_dot, psi_ddot, theta_ddot, p: VehicleParams) -> np.ndarray:
    # eq. (psi) with M_psi = 0 gives the tires' part of psi_ddot; the rest is the moment.
    _, tire_psi_ddot = lateral_rates(beta, psi_dot, v, 0.0, p)
    m_psi = p.i_z * (psi_ddot - tire_psi_ddot)
    # eq. (roll) with M_theta = 0 gives gravity's and a_y's part of theta_ddot.
    m_theta = p.i_x * (theta_ddot - roll_accel(theta, a_y, 0.0, p))
    return np.stack(np.broadcast_arrays(v_dot, m_psi, m_theta), axis=-1)


def delivered_command(z_prev, z, z_next, a_y, dt: float, vehicle: VehicleParams) -> np.ndarray:
    """(..., 3) delivered [a_x, M_psi, M_theta] at z from its neighbours dt before and after."""
    z_prev, z, z_next = (np.asarray(a, dtype=float) for a in (z_prev, z, z_next))
    d = (z_next - z_prev) / (2.0 * dt)
    return _invert(z[..., V], z[..., BETA], z[..., PSI_DOT], z[..., THETA], np.asarray(a_y, dtype=float),
                   d[..., V], d[..., PSI_DOT], d[..., THETA_DOT], vehicle)


def delivered_step(z_prev, z, a_y, dt: float, vehicle: VehicleParams) -> np.ndarray:
    """(..., 3) delivered command over the step z_prev -> z (dt), at the step's midpoint; a_y is
    the step's mean lateral acceleration."""
    z_prev, z = np.asarray(z_prev, dtype=float), np.asarray(z, dtype=float)
    d = (z - z_prev) / dt
    mid = 0.5 * (z_prev + z)
    return _invert(mid[..., V], mid[..., BETA], mid[..., PSI_DOT], mid[..., THETA], np.asarray(a_y, dtype=float),
                   d[..., V], d[..., PSI_DOT], d[..., THETA_DOT], vehicle)


def heading_lateral_accel(v_world_prev, v_world, psi_prev, psi, dt: float) -> np.ndarray:
    """(...,) mean lateral acceleration [m/s^2] over a step in the heading frame (left +), from the
    world-frame horizontal velocities (..., >=2) at its ends: the a_y of eq. (roll), measured."""
    v0, v1 = np.asarray(v_world_prev, dtype=float), np.asarray(v_world, dtype=float)
    acc = (v1[..., :2] - v0[..., :2]) / dt
    psi_mid = 0.5 * (np.asarray(psi_prev, dtype=float) + np.asarray(psi, dtype=float))
    return -np.sin(psi_mid) * acc[..., 0] + np.cos(psi_mid) * acc[..., 1]

