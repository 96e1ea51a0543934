"""The raceline NLP's initial guess: pure NumPy functions, one job each.

Warm start (`warm_guess`): a minimum-curvature path (box-constrained QP over n), a periodic
forward-backward speed profile under v_max, a_x and v |kappa| <= psi_dot_max, and beta, psi_dot,
M_psi from steady cornering. Measured on the L-track (`rollrace bench raceline`): it takes 2 ms
and saves IPOPT only 2 of ~28 iterations over a naive centerline guess, because this NLP is
benign; ~70% of the ~0.4 s is CasADi building the derivatives, ~25% the IPOPT iterations.

Node states are rows (n, xi, v, beta, psi_dot), the NLP's Frenet states; inputs rows
(a_x [m/s^2], M_psi [N m]).
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from scipy import sparse

from controller.model import lateral_coeffs
from controller.params import Params

WARM_SPEED_MARGIN = 0.97  # the warm-start speed profile uses this share of psi_dot_max


def min_curvature_offsets(x, y, psi, n_lo, n_hi) -> np.ndarray:
    """Offsets n (left positive) of the closed path P = C + n N(psi) with the least squared
    second difference (a curvature proxy), n_lo <= n <= n_hi: a small box-constrained QP."""
    m = len(x)
    d2 = sparse.diags([np.ones(m - 1), -2.0 * np.ones(m), np.ones(m - 1)], [-1, 0, 1], format="lil")
    d2[0, m - 1] = d2[m - 1, 0] = 1.0
    d2 = d2.tocsr()
    a = sparse.vstack([d2 @ sparse.diags(-np.sin(psi)), d2 @ sparse.diags(np.cos(psi))]).tocsr()
    b = -np.concatenate([d2 @ x, d2 @ y])
    hess = (a.T @ a).tocsc()
    hess.sort_indices()  # CasADi wants compressed columns with sorted rows
    h = ca.DM(ca.Sparsity(m, m, hess.indptr.tolist(), hess.indices.tolist()), hess.data)
    qp = ca.conic("min_curvature", "qrqp", {"h": h.sparsity()},
                  {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False})
    sol = qp(h=h, g=-(a.T @ b), lbx=n_lo, ubx=n_hi)
    return np.clip(np.asarray(sol["x"]).ravel(), n_lo, n_hi)


def path_geometry(px, py, psi_ref):
    """(tangent heading near psi_ref, curvature, chord length to the next point) of a closed polyline."""
    seg = np.hypot(np.roll(px, -1) - px, np.roll(py, -1) - py)
    cx, cy = np.roll(px, -1) - np.roll(px, 1), np.roll(py, -1) - np.roll(py, 1)
    chi = psi_ref + np.angle(np.exp(1j * (np.arctan2(cy, cx) - psi_ref)))
    dchi = np.angle(np.exp(1j * (np.roll(chi, -1) - np.roll(chi, 1))))
    return chi, dchi / (seg + np.roll(seg, 1)), seg


def speed_profile(v_limit, seg, a_max, a_min) -> np.ndarray:
    """Periodic forward-backward profile: v <= v_limit, v dv/ds within [a_min, a_max] (a_min < 0)."""
    m = len(v_limit)
    k0 = int(np.argmin(v_limit))  # start where the limit binds: the wrap-around then settles
    v, sg = np.roll(np.asarray(v_limit, float), -k0), np.roll(seg, -k0)
    for _ in range(2):
        for k in range(m):
            v[(k + 1) % m] = min(v[(k + 1) % m], math.sqrt(v[k] ** 2 + 2.0 * a_max * sg[k]))
        for k in range(m, 0, -1):
            v[k - 1] = min(v[k - 1], math.sqrt(v[k % m] ** 2 - 2.0 * a_min * sg[k - 1]))
    return np.roll(v, k0)


def steady_lateral(v, psi_dot, vp):
    """(beta, M_psi) of steady cornering: beta_dot = 0 and psi_ddot = 0 in eqs. (beta), (psi)."""
    a11, a12, a21, a22 = lateral_coeffs(v, vp)
    beta = -a12 / a11 * psi_dot
    return beta, -vp.i_z * (a21 * beta + a22 * psi_dot)


def warm_guess(xc, yc, psic, n_lo, n_hi, params: Params):
    """Node states (5, N) and inputs (2, N): min-curvature path, speed profile, steady state."""
    vp, b, soft = params.vehicle, params.mpc.bounds, params.mpc.soft
    margin = np.minimum(0.02, 0.25 * (n_hi - n_lo))
    n = min_curvature_offsets(xc, yc, psic, n_lo + margin, n_hi - margin)
    chi, kappa, seg = path_geometry(xc - n * np.sin(psic), yc + n * np.cos(psic), psic)
    with np.errstate(divide="ignore"):
        v_limit = np.minimum(b.v_max, WARM_SPEED_MARGIN * soft.psi_dot_max / np.abs(kappa))
    v = speed_profile(np.maximum(v_limit, b.v_min), seg, b.a_x_max, b.a_x_min)
    a_x = np.clip((np.roll(v, -1) ** 2 - v**2) / (2.0 * seg), b.a_x_min, b.a_x_max)
    psi_dot = np.clip(v * kappa, -soft.psi_dot_max, soft.psi_dot_max)
    beta, m_psi = steady_lateral(v, psi_dot, vp)
    beta = np.clip(beta, -soft.beta_max, soft.beta_max)
    return np.vstack([n, chi - beta - psic, v, beta, psi_dot]), np.vstack([a_x, m_psi])


def naive_guess(xc, yc, psic, n_lo, n_hi, params: Params):
    """Centerline at 1 m/s, no slip, no yaw rate: the baseline the warm start is measured against."""
    b = params.mpc.bounds
    z = np.zeros(len(xc))
    v = np.full(len(xc), min(max(1.0, b.v_min), b.v_max))
    return np.vstack([np.clip(z, n_lo, n_hi), z, v, z, z]), np.vstack([z, z])
