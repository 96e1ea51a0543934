"""Tire and load functions of the four-wheel plant: plain floats in and out, one job each.

Written with `math` on Python floats (no NumPy): the plant calls them four times per 2 ms
step and a NumPy call costs more than the whole arithmetic here.

Conventions (body frame, x forward, y left, z up): wheel lateral force F_y opposes the
wheel's lateral slip (F_y = -C tan(alpha) in the linear range, as eq. (beta) of the paper
implies); LTR > 0 when the right wheels carry more (left turn).
"""

from __future__ import annotations

import math


def quasi_static_loads(a_x: float, a_y: float, theta: float, m: float, g: float, h: float, w: float,
                       l_f: float, l_r: float) -> tuple[float, float, float, float, float]:
    """Unclipped normal loads (N_FR, N_FL, N_RR, N_RL) [N] and the LTR they carry.

    Axles: static split m g (L_r, L_f) / L plus the longitudinal transfer m a_x h / L (front
    unloads under acceleration). Left/right: per axle (N_R - N_L) / (N_R + N_L) = LTR of
    eq. (ltr), 2h/w (a_y/g cos(theta) + sin(theta)): the roll-moment balance of a body whose
    CG sits h above the ground, roll stiffness distributed like the axle loads (same LTR on
    both axles). Quasi-static: the roll-inertia term I_x theta_ddot of the exact balance and
    the vertical motion of the CG are neglected. A load <= 0 is a lifted wheel; the caller clips.
    """
    length = l_f + l_r
    n_f = m * (g * l_r - a_x * h) / length
    n_r = m * (g * l_f + a_x * h) / length
    ltr = 2.0 * h / w * (a_y / g * math.cos(theta) + math.sin(theta))  # eq. (ltr)
    return 0.5 * n_f * (1.0 + ltr), 0.5 * n_f * (1.0 - ltr), 0.5 * n_r * (1.0 + ltr), 0.5 * n_r * (1.0 - ltr), ltr


def load_sensitive_mu(mu: float, k: float, n: float, n0: float) -> float:
    """Friction coefficient of a tire under load n: mu (1 - k (n - n0) / n0), never negative.

    Tire load sensitivity (a real rubber property: the friction coefficient falls as the
    contact pressure grows). It makes mu_i N_i concave in N_i, so moving load from the inner
    to the outer wheels lowers the sum of the four friction limits.
    """
    return max(0.0, mu * (1.0 - k * (n - n0) / n0))


def fiala_lateral(tan_alpha: float, c: float, f_max: float) -> tuple[float, float]:
    """Brush (Fiala) lateral force and its slope dF_y/d tan(alpha).

    F_y = -C z (1 - s + s^2/3), s = C |z| / (3 F_max), z = tan(alpha), for s < 1; -F_max sign(z)
    beyond (the whole contact patch slides). Slope C (1 - s)^2: C at zero slip, 0 at saturation.
    """
    if f_max <= 0.0 or c <= 0.0:
        return 0.0, 0.0
    s = c * abs(tan_alpha) / (3.0 * f_max)
    if s >= 1.0:
        return (-f_max if tan_alpha > 0.0 else f_max), 0.0
    return -c * tan_alpha * (1.0 - s + s * s / 3.0), c * (1.0 - s) * (1.0 - s)


def longitudinal_capacity(f_max: float, f_y: float) -> float:
    """Longitudinal force a wheel can still carry at lateral force f_y: sqrt(F_max^2 - F_y^2).

    The friction circle |(F_x, F_y)| <= mu_i N_i with the lateral force served first, as a
    traction controller does (it limits wheel slip so the tire keeps its cornering force).
    """
    rest = f_max * f_max - f_y * f_y
    return math.sqrt(rest) if rest > 0.0 else 0.0


def split_side(f_side: float, n_a: float, n_b: float, cap_a: float, cap_b: float) -> tuple[float, float]:
    """One side's longitudinal force over its front (a) and rear (b) wheel, by normal-load share.

    A wheel's share above its capacity goes to the other wheel; |f_side| <= cap_a + cap_b is
    the caller's job, so both results fit their capacities.
    """
    n = n_a + n_b
    if n <= 0.0:
        return 0.0, 0.0
    f_a = f_side * n_a / n
    f_b = f_side - f_a
    if abs(f_a) > cap_a:
        f_a = math.copysign(cap_a, f_a)
        f_b = f_side - f_a
    elif abs(f_b) > cap_b:
        f_b = math.copysign(cap_b, f_b)
        f_a = f_side - f_b
    return f_a, f_b


def side_forces(f_drive: float, m_psi: float, w: float, cap_right: float, cap_left: float) -> tuple[float, float]:
    """Skid-steer side totals (F_right, F_left) for a drive force and a yaw moment, within capacity.

    F_R,L = F/2 +- M_psi/w (so (w/2)(F_R - F_L) = M_psi and F_R + F_L = F). Drive first: F/2
    is limited to what the weaker side can carry; the yaw pair M_psi/w then gets what both
    sides have left. An unloaded inner side thus caps the yaw moment.
    """
    lim = min(cap_right, cap_left)
    half = min(max(0.5 * f_drive, -lim), lim)
    pair = m_psi / w
    upper = min(cap_right - half, cap_left + half)
    lower = -min(cap_right + half, cap_left - half)
    pair = min(max(pair, lower), upper)
    return half + pair, half - pair
