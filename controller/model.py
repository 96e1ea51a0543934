"""Vehicle model of the paper: dynamic bicycle plus an active roll DOF, LTR, discretization.

State z = [x, y, psi, psi_dot, theta, theta_dot, v, beta] (eq. state), input
u = [a_x, M_psi, M_theta]. Every function is written once over a backend picked from its
arguments, so the same expressions serve NumPy (plants, tests) and CasADi SX/MX (MPC,
raceline).

Discretization. The (beta, psi_dot) pair is linear at fixed v (eqs. beta, psi) and stiff:
eigenvalues about -349/s at 0.3 m/s, -104/s at 1 m/s. One RK4 step over the MPC's 0.1 s
amplifies it below ~3 m/s. `discrete_step` therefore offers
  * "exp-rk4" (default): the pair is solved exactly over the step with v frozen at the step's
    mid speed v_k + a_x dt/2 (exact zero-order-hold solution, stable for every v since both
    eigenvalues are negative), and RK4 integrates the non-stiff rest (x, y, psi, theta,
    theta_dot, v), reading beta and psi_dot at the RK4 nodes from that exact solution;
  * "rk4": classic RK4 with `substeps` substeps (16 are stable down to ~0.3 m/s).
"""

from __future__ import annotations

import math
import sys
from typing import Callable, Sequence

import numpy as np

from controller.params import ModelScheme, VehicleParams

X, Y, PSI, PSI_DOT, THETA, THETA_DOT, V, BETA = range(8)
A_X, M_PSI, M_THETA = range(3)
NX, NU = 8, 3


class _NumpyOps:
    sin, cos, exp, sqrt, arctan = np.sin, np.cos, np.exp, np.sqrt, np.arctan
    fmax = staticmethod(np.maximum)

    @staticmethod
    def if_else(cond, a, b):
        return np.where(cond, a, b)

    @staticmethod
    def vec(items):
        return np.array([np.asarray(i, dtype=float) for i in items], dtype=float)


def _casadi():
    # CasADi only where a symbolic model is built (the MPC): the numeric model runs on the robot's
    # computer (controller.onboard), which has no CasADi.
    import casadi

    return casadi


def _is_casadi(a) -> bool:
    ca = sys.modules.get("casadi")  # not imported: nothing can be a CasADi value
    return ca is not None and isinstance(a, (ca.SX, ca.MX, ca.DM))


class _CasadiOps:
    @staticmethod
    def sin(a):
        return _casadi().sin(a)

    @staticmethod
    def cos(a):
        return _casadi().cos(a)

    @staticmethod
    def exp(a):
        return _casadi().exp(a)

    @staticmethod
    def sqrt(a):
        return _casadi().sqrt(a)

    @staticmethod
    def arctan(a):
        return _casadi().atan(a)

    @staticmethod
    def fmax(a, b):
        return _casadi().fmax(a, b)

    @staticmethod
    def if_else(cond, a, b):
        return _casadi().if_else(cond, a, b)

    @staticmethod
    def vec(items):
        return _casadi().vertcat(*items)


class _MathOps:
    """Plain Python floats (a low level's command, a cold start's guess): the math module, as
    those callers computed it inline before; NumPy's arctan may differ in the last bit."""

    sin, cos, arctan = math.sin, math.cos, math.atan


def _scalar_ops(*args):
    # type() and not isinstance: np.float64 is a float subclass and keeps NumPy's functions.
    if all(type(a) in (float, int) for a in args):
        return _MathOps
    return _ops(*args)


def _ops(*args):
    for a in args:
        if _is_casadi(a):
            return _CasadiOps
        if isinstance(a, (list, tuple)) and any(_is_casadi(i) for i in a):
            return _CasadiOps
    return _NumpyOps


def _unpack(z: Sequence) -> list:
    return [z[i] for i in range(NX)]


def lateral_coeffs(v, p: VehicleParams):
    """(a11, a12, a21, a22) of d/dt [beta, psi_dot] = A(v) [beta, psi_dot] + [0, M_psi/I_z].

    Eqs. (beta) and (psi), with v replaced by max(v, v_guard) where it divides.
    """
    o = _ops(v)
    ve = o.fmax(v, p.v_guard)
    a11 = -(p.c_af + p.c_ar) / (p.m * ve)
    a12 = (-p.c_af * p.l_f + p.c_ar * p.l_r) / (p.m * ve**2) - 1.0
    a21 = (-p.c_af * p.l_f + p.c_ar * p.l_r) / p.i_z
    a22 = -(p.c_af * p.l_f**2 + p.c_ar * p.l_r**2) / (p.i_z * ve)
    return a11, a12, a21, a22


def lateral_rates(beta, psi_dot, v, m_psi, p: VehicleParams):
    """(beta_dot, psi_ddot): eqs. (beta) and (psi)."""
    a11, a12, a21, a22 = lateral_coeffs(v, p)
    return a11 * beta + a12 * psi_dot, a21 * beta + a22 * psi_dot + m_psi / p.i_z


def lateral_accel(beta, psi_dot, v, m_psi, p: VehicleParams):
    """a_y = v (beta_dot + psi_dot) (sec. roll dynamics). M_psi does not enter beta_dot."""
    beta_dot, _ = lateral_rates(beta, psi_dot, v, m_psi, p)
    return v * (beta_dot + psi_dot)


def roll_accel(theta, a_y, m_theta, p: VehicleParams):
    """theta_ddot, eq. (roll)."""
    o = _ops(theta, a_y, m_theta)
    return (-p.m * p.g * p.h * o.sin(theta) - p.m * a_y * p.h * o.cos(theta) + m_theta) / p.i_x


def ltr(a_y, theta, p: VehicleParams):
    """Load transfer ratio, eq. (ltr): 0 = even left/right load, |1| = wheel lift-off."""
    return ltr_hw(a_y, theta, p.h, p.w, p.g)


def ltr_hw(a_y, theta, h: float, w: float, g: float):
    """Eq. (ltr) for a body of CG height h and track width w (a plant's own geometry)."""
    o = _scalar_ops(a_y, theta)
    return 2.0 * h / w * (a_y / g * o.cos(theta) + o.sin(theta))


def theta_star(v, psi_dot, p: VehicleParams):
    """Roll angle that zeroes LTR in steady cornering, eq. (thetastar)."""
    o = _scalar_ops(v, psi_dot)
    return -o.arctan(v * psi_dot / p.g)


def f(z, u, p: VehicleParams):
    """Continuous dynamics z_dot = f(z, u): eqs. (kin), (beta), (psi), (roll)."""
    o = _ops(z, u)
    x, y, psi, psi_dot, theta, theta_dot, v, beta = _unpack(z)
    a_x, m_psi, m_theta = u[A_X], u[M_PSI], u[M_THETA]
    beta_dot, psi_ddot = lateral_rates(beta, psi_dot, v, m_psi, p)
    a_y = v * (beta_dot + psi_dot)
    return o.vec([
        v * o.cos(psi + beta),
        v * o.sin(psi + beta),
        psi_dot,
        psi_ddot,
        theta_dot,
        roll_accel(theta, a_y, m_theta, p),
        a_x,
        beta_dot,
    ])


def rk4(fun: Callable, z, u, h: float):
    """One classic fourth-order Runge-Kutta step of z_dot = fun(z, u), u held constant."""
    k1 = fun(z, u)
    k2 = fun(z + 0.5 * h * k1, u)
    k3 = fun(z + 0.5 * h * k2, u)
    k4 = fun(z + h * k3, u)
    return z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def lateral_exact(beta, psi_dot, v, m_psi, t, p: VehicleParams):
    """Exact (beta, psi_dot) after time t with v and M_psi held constant.

    x(t) = e^{At} x0 + A^{-1} (e^{At} - I) c, c = [0, M_psi/I_z]. For the 2x2 A the
    exponential is written with its eigenvalues l1,2 = s +- q (s = tr/2,
    q^2 = ((a11 - a22)/2)^2 + a12 a21) as e^{At} = E0 I + E1 (A - s I), where
    E0 = (e^{l1 t} + e^{l2 t})/2 and E1 = (e^{l1 t} - e^{l2 t})/(2q): no cosh/sinh of large
    arguments. q^2 < 0 (complex pair) only happens above ~7 m/s; it is handled with cos/sin.
    det(A) > 0 for every v, so A is invertible.
    """
    o = _ops(beta, psi_dot, v, m_psi)
    a11, a12, a21, a22 = lateral_coeffs(v, p)
    s = 0.5 * (a11 + a22)
    q2 = (0.5 * (a11 - a22)) ** 2 + a12 * a21
    tiny = 1e-12
    qr = o.sqrt(o.fmax(q2, tiny))
    qi = o.sqrt(o.fmax(-q2, tiny))
    es = o.exp(s * t)
    e0_real = 0.5 * (o.exp((s + qr) * t) + o.exp((s - qr) * t))
    e1_real = 0.5 * (o.exp((s + qr) * t) - o.exp((s - qr) * t)) / qr
    e0_cplx = es * o.cos(qi * t)
    e1_cplx = es * o.sin(qi * t) / qi
    real = q2 >= 0
    e0 = o.if_else(real, e0_real, e0_cplx)
    e1 = o.if_else(real, e1_real, e1_cplx)
    p11 = e0 + e1 * (a11 - s)
    p12 = e1 * a12
    p21 = e1 * a21
    p22 = e0 + e1 * (a22 - s)
    c2 = m_psi / p.i_z
    # A^{-1} (Phi - I) [0, c2]
    det = a11 * a22 - a12 * a21
    w1, w2 = p12 * c2, (p22 - 1.0) * c2
    f1 = (a22 * w1 - a12 * w2) / det
    f2 = (-a21 * w1 + a11 * w2) / det
    return p11 * beta + p12 * psi_dot + f1, p21 * beta + p22 * psi_dot + f2


def _exp_rk4_step(z, u, p: VehicleParams, h: float):
    o = _ops(z, u)
    x, y, psi, psi_dot, theta, theta_dot, v, beta = _unpack(z)
    a_x, m_psi, m_theta = u[A_X], u[M_PSI], u[M_THETA]
    v_mid = v + 0.5 * h * a_x
    lat = [
        (beta, psi_dot),
        lateral_exact(beta, psi_dot, v_mid, m_psi, 0.5 * h, p),
        lateral_exact(beta, psi_dot, v_mid, m_psi, h, p),
    ]

    def rest(q, node):
        # q = [x, y, psi, theta, theta_dot, v]; beta, psi_dot from the exact solution.
        b, r = lat[node]
        a_y = lateral_accel(b, r, q[5], m_psi, p)
        return [
            q[5] * o.cos(q[2] + b),
            q[5] * o.sin(q[2] + b),
            r,
            q[4],
            roll_accel(q[3], a_y, m_theta, p),
            a_x,
        ]

    q0 = [x, y, psi, theta, theta_dot, v]
    k1 = rest(q0, 0)
    k2 = rest([a + 0.5 * h * k for a, k in zip(q0, k1)], 1)
    k3 = rest([a + 0.5 * h * k for a, k in zip(q0, k2)], 1)
    k4 = rest([a + h * k for a, k in zip(q0, k3)], 2)
    q1 = [a + h / 6.0 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(q0, k1, k2, k3, k4)]
    beta1, psi_dot1 = lat[2]
    return o.vec([q1[0], q1[1], q1[2], psi_dot1, q1[3], q1[4], q1[5], beta1])


def discrete_step(z, u, p: VehicleParams, dt: float, scheme: ModelScheme = ModelScheme()):
    """z_{k+1} = f_d(z_k, u_k) over dt with the chosen scheme (see module docstring)."""
    if scheme.name == "exp-rk4":
        h = dt / scheme.substeps
        for _ in range(scheme.substeps):
            z = _exp_rk4_step(z, u, p, h)
        return z
    if scheme.name == "rk4":
        h = dt / scheme.substeps
        if not _is_casadi(z):
            z = np.asarray(z, dtype=float)
        for _ in range(scheme.substeps):
            z = rk4(lambda zz, uu: f(zz, uu, p), z, u, h)
        return z
    raise ValueError(f"unknown discretization scheme {scheme.name!r} (use 'exp-rk4' or 'rk4')")


def casadi_discrete(p: VehicleParams, dt: float, scheme: ModelScheme = ModelScheme()) -> "casadi.Function":
    """f_d as a CasADi Function (z, u) -> z_next over SX."""
    ca = _casadi()
    z = ca.SX.sym("z", NX)
    u = ca.SX.sym("u", NU)
    return ca.Function("f_d", [z, u], [discrete_step(z, u, p, dt, scheme)], ["z", "u"], ["z_next"])


def lateral_jacobian(v: float, p: VehicleParams, dt: float, scheme: ModelScheme) -> np.ndarray:
    """d(beta, psi_dot)_{k+1} / d(beta, psi_dot)_k of the one-step map at speed v, a_x = 0."""
    fd = casadi_discrete(p, dt, scheme)
    ca = _casadi()
    z = ca.SX.sym("z", NX)
    u = ca.SX.sym("u", NU)
    out = fd(z, u)
    idx = [BETA, PSI_DOT]
    jac = ca.Function("j", [z, u], [ca.jacobian(out[idx], z[idx])])
    z0 = np.zeros(NX)
    z0[V] = v
    return np.array(jac(z0, np.zeros(NU)))
