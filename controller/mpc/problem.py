"""The paper's tracking FTOCP (eq. ftocp) as data: stage-cost terms, weights, bounds.

Shared by the fast solver (`controller.mpc.solver`) and the plain IPOPT baseline
(`controller.mpc.baseline`) so both solve exactly the same problem.

Every cost term of the paper is a square, so the whole objective is a sum of squared
residuals: w (1 - cos d) = (sqrt(2 w) sin(d/2))^2 and w max(0, r)^2 = (sqrt(w) max(0, r))^2.
That is what lets the fast solver use a Gauss-Newton Hessian.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca

from controller.model import BETA, PSI, PSI_DOT, THETA, V, X, Y, casadi_discrete, ltr
from controller.params import MPCParams, Params, VehicleParams

# z^d columns: the raceline reference of eq. (zd).
REF_X, REF_Y, REF_PSI, REF_V = range(4)
NREF = 4


def _pos(r):
    return ca.fmax(0.0, r)


def lateral_deviation(z, zd):
    """Signed offset of the robot from the raceline tangent at psi_d, left positive."""
    return -ca.sin(zd[REF_PSI]) * (z[X] - zd[REF_X]) + ca.cos(zd[REF_PSI]) * (z[Y] - zd[REF_Y])


def tb_residuals(z, zd, two_sided: bool) -> list:
    """Track-boundary term. The paper prints max(0, e)^2, which only penalizes deviations
    to the left, while its text says the term penalizes lateral deviation. One-sided, our
    runs drift up to 0.68 m right of the raceline (off the track); two-sided is the default,
    the printed form is `mpc.tb_one_sided = true`."""
    e = lateral_deviation(z, zd)
    return [_pos(e), _pos(-e)] if two_sided else [_pos(e)]


@dataclass(frozen=True)
class StageTerm:
    """One row of eq. (stagecost): func(z, z^d) gives the unweighted residuals r, the row's
    cost is weight * |r|^2."""

    func: Callable[[ca.SX, ca.SX], list]
    weight: float


def stage_terms(mpc: MPCParams, vehicle: VehicleParams) -> dict[str, StageTerm]:
    """The rows of eq. (stagecost) in the paper's order, weights from table 'Stage Cost Weights'."""
    s, w, g = mpc.soft, mpc.weights, vehicle.g
    two_sided = not mpc.tb_one_sided
    terms = {
        # 1 - cos(psi - psi_d) = 2 sin^2((psi - psi_d)/2)
        "psi": StageTerm(lambda z, zd: [math.sqrt(2.0) * ca.sin(0.5 * (z[PSI] - zd[REF_PSI]))], w.psi),
        "v": StageTerm(lambda z, zd: [z[V] - zd[REF_V]], w.v),
        "p": StageTerm(lambda z, zd: [z[X] - zd[REF_X], z[Y] - zd[REF_Y]], w.p),
        "beta": StageTerm(lambda z, zd: [_pos(z[BETA] - s.beta_max), _pos(-z[BETA] - s.beta_max)], w.beta),
        "psi_dot": StageTerm(lambda z, zd: [_pos(z[PSI_DOT] - s.psi_dot_max), _pos(-z[PSI_DOT] - s.psi_dot_max)],
                             w.psi_dot),
        # Lateral deviation from the raceline tangent at psi_d; one- or two-sided, see tb_residuals.
        "tb": StageTerm(lambda z, zd: tb_residuals(z, zd, two_sided), w.tb),
        # v psi_dot + g theta = 0 is LTR = 0 (eq. thetastar)
        "theta_star": StageTerm(lambda z, zd: [z[V] * z[PSI_DOT] + g * z[THETA]], w.theta_star),
        "theta": StageTerm(lambda z, zd: [_pos(z[THETA] - s.theta_max), _pos(-z[THETA] - s.theta_max)], w.theta),
    }
    bound = mpc.ltr_bound
    if bound.ltr_max > 0:  # not in the paper (mpc.ltr_bound): absent, the problem is exactly the paper's
        def ltr_residuals(z, zd):
            x = ltr(z[V] * z[PSI_DOT], z[THETA], vehicle)
            return [_pos(x - bound.ltr_max), _pos(-x - bound.ltr_max)]
        terms["ltr"] = StageTerm(ltr_residuals, bound.weight)
    return terms


def stage_residuals(z, zd, mpc: MPCParams, vehicle: VehicleParams) -> ca.SX:
    """sqrt(w_j) * residuals of every stage term, stacked (so |r|^2 = w^T l(z, z^d))."""
    out = []
    for term in stage_terms(mpc, vehicle).values():
        out += [math.sqrt(term.weight) * r for r in term.func(z, zd)]
    return ca.vertcat(*out)


def stage_cost_terms(z, zd, mpc: MPCParams, vehicle: VehicleParams) -> dict[str, ca.SX]:
    """Each weighted term w_j l_j(z, z^d) on its own (for telemetry and tests)."""
    return {name: term.weight * ca.sumsqr(ca.vertcat(*term.func(z, zd)))
            for name, term in stage_terms(mpc, vehicle).items()}


def input_residuals(u, mpc: MPCParams) -> ca.SX:
    r = mpc.r
    return ca.vertcat(math.sqrt(r.a_x) * u[0], math.sqrt(r.m_psi) * u[1], math.sqrt(r.m_theta) * u[2])


def rate_residuals(du, mpc: MPCParams) -> ca.SX:
    r = mpc.r_delta
    return ca.vertcat(math.sqrt(r.a_x) * du[0], math.sqrt(r.m_psi) * du[1], math.sqrt(r.m_theta) * du[2])


@dataclass(frozen=True)
class InputBounds:
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


def input_bounds(mpc: MPCParams, roll: bool) -> InputBounds:
    """Eqs. (ftocp_abound), (ftocp_Mbound); M_psi is unbounded in the paper. roll=False: M_theta = 0."""
    b = mpc.bounds
    m = b.m_theta_max if roll else 0.0
    return InputBounds((b.a_x_min, -math.inf, -m), (b.a_x_max, math.inf, m))


def prediction_model(params: Params, roll: bool) -> ca.Function:
    """f_d the MPC predicts with: the paper's model for both roll ON and OFF.

    Roll OFF only fixes M_theta = 0 (input bounds), as the paper's baseline does; its model
    then predicts the body swinging freely about theta* (the undamped roll equation).
    """
    del roll  # same model either way; kept so a variant can differ here and only here
    return casadi_discrete(params.vehicle, params.mpc.dt, params.mpc.scheme)
