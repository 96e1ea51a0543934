"""Tire and load functions of the four-wheel plant: plain floats in and out, one job each.

Written with `math` on Python floats (no NumPy): the plant calls them four times per 2 ms
step and a NumPy call costs more than the whole arithmetic here.

Conventions (body frame, x forward, y left, z up): a wheel's force opposes its slip. With
the contact point moving at (v_x,i, v_y,i) over the ground and the wheel's surface speed
u_i, the longitudinal slip is kappa = (u_i - v_x,i) / max(|v_x,i|, v_guard) (> 0: the wheel
turns faster than the ground passes, it drives) and the lateral slip tan(alpha) =
v_y,i / max(|v_x,i|, v_guard); in the linear range F_x = C kappa, F_y = -C tan(alpha) (the
lateral sign as eq. (beta) of the paper implies). LTR > 0 when the right wheels carry more
(left turn).
"""

from __future__ import annotations

import math

from controller.model import ltr_hw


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
    ltr = ltr_hw(float(a_y), float(theta), h, w, g)  # floats: math.cos/sin, as this line computed it before
    return 0.5 * n_f * (1.0 + ltr), 0.5 * n_f * (1.0 - ltr), 0.5 * n_r * (1.0 + ltr), 0.5 * n_r * (1.0 - ltr), ltr


def load_sensitive_mu(mu: float, k: float, n: float, n0: float) -> float:
    """Friction coefficient of a tire under load n: mu (1 - k (n - n0) / n0), never negative.

    Tire load sensitivity (a real rubber property: the friction coefficient falls as the
    contact pressure grows). It makes mu_i N_i concave in N_i, so moving load from the inner
    to the outer wheels lowers the sum of the four friction limits.
    """
    return max(0.0, mu * (1.0 - k * (n - n0) / n0))


def fiala(sigma: float, c: float, f_max: float) -> tuple[float, float]:
    """Brush (Fiala) force magnitude at slip sigma >= 0 and its slope d|F|/d sigma.

    |F| = C sigma (1 - s + s^2/3), s = C sigma / (3 F_max), for s < 1; F_max beyond (the
    whole contact patch slides). Slope C (1 - s)^2: C at zero slip, 0 at saturation.
    """
    if f_max <= 0.0 or c <= 0.0:
        return 0.0, 0.0
    s = c * sigma / (3.0 * f_max)
    if s >= 1.0:
        return f_max, 0.0
    return c * sigma * (1.0 - s + s * s / 3.0), c * (1.0 - s) * (1.0 - s)


def combined_slip(kappa: float, tan_alpha: float, c: float, f_max: float
                  ) -> tuple[float, float, float, float, float, float]:
    """Combined-slip brush force (F_x, F_y) and its slip Jacobian.

    Isotropic brush (same stiffness C along and across the wheel): the slip vector is
    (kappa, tan alpha), sigma = hypot(kappa, tan alpha), |F| = fiala(sigma, C, F_max) and the
    force opposes the slip: F_x = |F| kappa / sigma, F_y = -|F| tan(alpha) / sigma. So
    |F| <= F_max whatever the slips, and a wheel spinning (large kappa) turns its force
    towards the longitudinal direction and loses lateral force (Coulomb friction along the
    sliding direction once saturated). Small slips: F_x = C kappa, F_y = -C tan(alpha).

    Returns (F_x, F_y, dF_x/dkappa, dF_x/dtan_alpha, dF_y/dkappa, dF_y/dtan_alpha). With
    G = |F| / sigma: dF_x/dkappa = G + G' kappa^2 / sigma, etc. (G' = dG/dsigma); a sliding
    wheel keeps the transverse stiffness F_max / sigma (the force direction still turns).
    """
    if f_max <= 0.0 or c <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    k_sat = 3.0 * f_max / c  # slip at which the whole patch slides
    sigma = math.hypot(kappa, tan_alpha)
    if sigma < k_sat:
        s = sigma / k_sat
        g = c * (1.0 - s + s * s / 3.0)  # |F| / sigma, finite at sigma = 0
        gp_over_sigma = c * (-1.0 + 2.0 * s / 3.0) / (k_sat * sigma) if sigma > 0.0 else 0.0
    else:
        g = f_max / sigma
        gp_over_sigma = -f_max / (sigma * sigma * sigma)
    fx, fy = g * kappa, -g * tan_alpha
    cross = gp_over_sigma * kappa * tan_alpha
    return (fx, fy, g + gp_over_sigma * kappa * kappa, cross,
            -cross, -(g + gp_over_sigma * tan_alpha * tan_alpha))
