"""Offline minimum-lap-time raceline (sec. raceline): a periodic FTOCP over a closed track.

Formulation (ours; the paper says "minimize lap time subject to the track and z_dot = f(z, u)"):
  * spatial, along the centerline arc length s, with Frenet states q = [n, xi, v, beta, psi_dot]:
    n the lateral offset (left positive), xi = psi - psi_c(s) the heading error, and the paper's
    v, beta, psi_dot; inputs u = [a_x, M_psi];
  * dt/ds = (1 - n kappa) / (v cos(xi + beta)) turns eqs. (kin), (beta), (psi) into
    dq/ds = f(q, u) dt/ds; the cost is the lap time, the integral of dt/ds over one lap;
  * periodic: the state at s = L is the state at s = 0 (the same NLP variables);
  * hard bounds: v in [v_min, v_max], a_x in [a_x_min, a_x_max], |beta| <= beta_max and
    |psi_dot| <= psi_dot_max (the paper's soft thresholds, hard here), and n keeps the robot's
    half-width off each border. M_psi is unbounded, as in the paper.
The roll DOF (theta, theta_dot, M_theta) is left out on purpose: in the paper's model roll is
driven by a_y but does not feed back into the planar eqs. (kin), (beta), (psi), so it cannot
change the minimum-time line, and M_theta is not a raceline decision.

Discretization: Radau IIA collocation, RADAU_DEGREE points per interval of `raceline.ds`,
inputs constant per interval. The (beta, psi_dot) pair is stiff (eigenvalues ~ -100/s at 1 m/s,
-349/s at 0.3 m/s: h lambda ~ -100 per 0.1 m of s), so explicit RK4 in s is unstable at this
step. Trapezoidal and Hermite-Simpson are A-stable but not L-stable: their amplification tends
to -1, a nearly free zig-zag mode the optimizer could exploit. Radau IIA is L-stable, of order 2d-1.

Warm start: `controller.raceline.warm_start`; the result: `controller.raceline.line.Raceline`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import casadi as ca
import numpy as np

from controller.model import lateral_rates
from controller.params import Params, to_dict
from controller.raceline.line import Raceline, RacelineError
from controller.raceline.warm_start import naive_guess, warm_guess
from controller.symbolic import BUILD_LOCK

# Collocation points per interval. On the L-track at ds = 0.1 m, d = 2 (order 3) gave 7.576 s in
# 0.4 s and d = 3 gave 7.601 s in 0.7 s; both tend to 7.55 s as ds -> 0 (inputs are constant per
# interval, so bang-bang switches cost first-order accuracy whatever the degree).
RADAU_DEGREE = 2
M_PSI_SCALE = 100.0  # [N m]; the NLP works with M_psi / M_PSI_SCALE (steady cornering needs ~50-150)
XI_MAX = 1.2  # [rad] |heading error| bound keeping cos(xi + beta) > 0 (dt/ds finite)
IPOPT_OPTIONS: dict[str, Any] = {"ipopt.mu_init": 1e-3}
NQ, NU_RL = 5, 2
N_, XI, V_, BETA_, PSI_DOT_ = range(NQ)

Progress = Callable[[float, str], None]


def _radau():
    """(tau with tau_0 = 0, c[j, r] = L_j'(tau_r) over all d+1 points, b[r] the quadrature
    weights of the d collocation points: integrals of their own Lagrange basis over [0, 1])."""
    d = RADAU_DEGREE
    tau = np.array([0.0] + ca.collocation_points(d, "radau"))

    def basis(points, j):
        poly = np.poly1d([1.0])
        for r, p in enumerate(points):
            if r != j:
                poly *= np.poly1d([1.0, -p]) / (points[j] - p)
        return poly

    c = np.array([np.polyder(basis(tau, j))(tau) for j in range(d + 1)])
    b = np.array([0.0] + [np.polyint(basis(tau[1:], j))(1.0) for j in range(d)])
    return tau, c, b


def _spatial_rates(params: Params) -> ca.Function:
    """(q, u, kappa) -> (dq/ds, dt/ds, ds_path/ds): the paper's planar model along s."""
    q, u, kap = ca.SX.sym("q", NQ), ca.SX.sym("u", NU_RL), ca.SX.sym("kappa")
    n, xi, v, beta, psi_dot = (q[i] for i in range(NQ))
    dsp = (1.0 - n * kap) / ca.cos(xi + beta)  # path length per centerline length
    dt = dsp / v
    # eqs. (beta), (psi), from controller.model
    beta_dot, psi_ddot = lateral_rates(beta, psi_dot, v, u[1] * M_PSI_SCALE, params.vehicle)
    # eq. (kin) in Frenet coordinates: n' = v sin(xi + beta) dt/ds, xi' = psi_dot dt/ds - kappa
    dq = ca.vertcat(dsp * ca.sin(xi + beta), psi_dot * dt - kap, u[0] * dt, beta_dot * dt, psi_ddot * dt)
    return ca.Function("rates", [q, u, kap], [dq, dt, dsp])


def _interval_function(h: float, params: Params) -> ca.Function:
    """One interval: (points [q_0 .. q_d], u, kappa at the points) -> (defects, time, path length)."""
    d = RADAU_DEGREE
    _, c, b = _radau()
    rates = _spatial_rates(params)
    qs = ca.SX.sym("q", NQ, d + 1)
    u, kap = ca.SX.sym("u", NU_RL), ca.SX.sym("kap", d + 1)
    defects, dt, dsp = [], 0, 0
    for r in range(1, d + 1):
        dq, dtr, dspr = rates(qs[:, r], u, kap[r])
        defects.append(ca.mtimes(qs, ca.DM(c[:, r])) - h * dq)
        dt += h * b[r] * dtr
        dsp += h * b[r] * dspr
    return ca.Function("interval", [qs, u, kap], [ca.vertcat(*defects), dt, dsp])


def _interval_columns(q, nodes_next):
    """(NQ, N (d+1)) points per interval: its d columns of Q plus the next node."""
    d, n_int = RADAU_DEGREE, nodes_next.shape[1]
    return ca.horzcat(*[ca.horzcat(q[:, k * d:(k + 1) * d], nodes_next[:, k]) for k in range(n_int)])


class _IterationCallback(ca.Callback):
    """IPOPT iteration callback: reports (iteration, objective) to a progress function."""

    def __init__(self, nx: int, ng: int, report: Callable[[int, float], None]):
        ca.Callback.__init__(self)
        self.sizes = {"f": 1, "x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "p": 0, "lam_p": 0}
        self.report, self.iteration = report, 0
        self.construct("raceline_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        self.iteration += 1
        self.report(self.iteration, float(arg[ca.nlpsol_out().index("f")]))
        return [0]


def relevant_params(params: Params) -> dict:
    """The parameters a raceline depends on (recorded in it and hashed by the cache)."""
    return {
        "vehicle": to_dict(params.vehicle),
        "bounds": to_dict(params.mpc.bounds),
        "soft": to_dict(params.mpc.soft),
        "raceline": to_dict(params.raceline),
        "method": {"formulation": "spatial-frenet", "collocation": f"radau-{RADAU_DEGREE}", "xi_max": XI_MAX},
    }


@dataclass(frozen=True)
class Grid:
    """The track sampled for the NLP: N intervals of h, Radau points s_k + tau_j h."""

    n_int: int
    h: float
    s_nodes: np.ndarray  # (N,)
    kappa: np.ndarray  # (N, d+1) centerline curvature at the points; column d is the next node
    n_lo: np.ndarray  # (N d,) bounds on n at the columns of Q
    n_hi: np.ndarray
    center: tuple  # (x, y, psi) of the centerline at the nodes


def nlp_grid(track, params: Params) -> Grid:
    """The track sampled at the NLP's intervals and Radau points, with the bounds on n there."""
    d, length = RADAU_DEGREE, float(track.length_m)
    n_int = max(8, int(round(length / params.raceline.ds)))
    h = length / n_int
    s_nodes = np.arange(n_int) * h
    s_pts = s_nodes[:, None] + _radau()[0][None, :] * h
    kappa = np.asarray(track.interp(s_pts.ravel())[3], dtype=float).reshape(n_int, d + 1)
    s_cols = s_pts[:, :d].ravel()
    half = 0.5 * params.vehicle.robot_width_m
    ts, closed = np.append(track.s, length), lambda w: np.append(w, w[0])
    n_hi = np.interp(s_cols, ts, closed(np.asarray(track.w_left, float))) - half
    n_lo = half - np.interp(s_cols, ts, closed(np.asarray(track.w_right, float)))
    if np.any(n_hi <= n_lo):
        raise RacelineError(f"track {track.name!r} is narrower than the robot ({params.vehicle.robot_width_m} m)")
    center = tuple(np.asarray(a, dtype=float) for a in track.interp(s_nodes)[:3])
    return Grid(n_int, h, s_nodes, kappa, n_lo, n_hi, center)


def _solver(grid: Grid, params: Params, callback) -> tuple[Any, ca.Function]:
    """(IPOPT solver over w = [vec(Q), vec(U)], the per-interval function)."""
    d, n_int = RADAU_DEGREE, grid.n_int
    interval = _interval_function(grid.h, params)
    q = ca.SX.sym("Q", NQ, n_int * d)
    u = ca.SX.sym("U", NU_RL, n_int)
    cols = _interval_columns(q, q[:, [((k + 1) % n_int) * d for k in range(n_int)]])  # periodic
    g, dts, _ = interval.map(n_int)(cols, u, ca.DM(grid.kappa.T))
    opts = {"expand": True, "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            "ipopt.max_iter": params.raceline.max_iter, "ipopt.tol": params.raceline.tol,
            "iteration_callback": callback, **IPOPT_OPTIONS}
    nlp = {"x": ca.veccat(q, u), "f": ca.sum2(dts), "g": ca.vec(g)}  # f: the lap time
    return ca.nlpsol("raceline", "ipopt", nlp, opts), interval


def _initial_point(guess: str, grid: Grid, params: Params) -> np.ndarray:
    d = RADAU_DEGREE
    make = warm_guess if guess == "warm" else naive_guess
    q0, u0 = make(*grid.center, grid.n_lo[::d], grid.n_hi[::d], params)
    u0[1] = u0[1] / M_PSI_SCALE  # the NLP's scaled M_psi
    q_next = np.roll(q0, -1, axis=1)  # interior points: linear between the nodes
    q = np.stack([q0 + tj * (q_next - q0) for tj in _radau()[0][:d]], axis=2).reshape(NQ, -1)
    q[N_] = np.clip(q[N_], grid.n_lo, grid.n_hi)
    return np.concatenate([q.ravel("F"), u0.ravel("F")])


def _variable_bounds(grid: Grid, params: Params):
    b, soft, cols = params.mpc.bounds, params.mpc.soft, grid.n_int * RADAU_DEGREE
    lo = np.array([0.0, -XI_MAX, b.v_min, -soft.beta_max, -soft.psi_dot_max])
    hi = np.array([0.0, XI_MAX, b.v_max, soft.beta_max, soft.psi_dot_max])
    qlo, qhi = np.tile(lo[:, None], (1, cols)), np.tile(hi[:, None], (1, cols))
    qlo[N_], qhi[N_] = grid.n_lo, grid.n_hi
    ulo = np.tile([[b.a_x_min], [-np.inf]], (1, grid.n_int))  # M_psi unbounded, as in the paper
    uhi = np.tile([[b.a_x_max], [np.inf]], (1, grid.n_int))
    return np.concatenate([qlo.ravel("F"), ulo.ravel("F")]), np.concatenate([qhi.ravel("F"), uhi.ravel("F")])


def optimize_raceline(track, params: Params = Params(), progress: Progress | None = None,
                      initial_guess: str = "warm") -> Raceline:
    """Minimum-lap-time raceline of a closed `track` (see the module docstring).

    `track` needs name, s, w_left, w_right, length_m and interp(s) -> (x, y, psi, kappa) (a
    `controller.track.Track`). `progress(fraction, message)` is called per phase and per IPOPT
    iteration. `initial_guess`: "warm" (the default) or "naive" (for the benchmark). If IPOPT
    fails from the warm start it is retried once from the naive guess.
    """
    if initial_guess not in ("warm", "naive"):
        raise ValueError(f"initial_guess must be 'warm' or 'naive', got {initial_guess!r}")
    with BUILD_LOCK:  # CasADi builds are not thread-safe (controller.symbolic)
        return _optimize(track, params, progress, initial_guess)


def _optimize(track, params: Params, progress: Progress | None, initial_guess: str) -> Raceline:
    report = progress or (lambda fraction, message: None)
    t_start = time.perf_counter()
    d, vp = RADAU_DEGREE, params.vehicle
    grid = nlp_grid(track, params)
    n_int, nq = grid.n_int, NQ * d * grid.n_int
    report(0.0, "building the NLP")
    callback = _IterationCallback(nq + NU_RL * n_int, nq, lambda it, f: report(
        0.1 + 0.85 * (1.0 - math.exp(-it / 25.0)), f"IPOPT iteration {it}: lap {f:.3f} s"))
    solver, interval = _solver(grid, params, callback)
    lbx, ubx = _variable_bounds(grid, params)
    failures = []
    for guess in dict.fromkeys([initial_guess, "naive"]):
        report(0.08, f"{guess} initial guess")
        w0 = _initial_point(guess, grid, params)
        report(0.1, f"solving (IPOPT, {guess} start)")
        callback.iteration = 0
        sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        if stats.get("success", False):
            break
        failures.append(f"{status} after {stats.get('iter_count', '?')} iterations from the {guess} start")
    else:
        raise RacelineError(f"IPOPT failed on track {track.name!r}: " + "; ".join(failures))

    w = np.asarray(sol["x"]).ravel()
    qs, us = w[:nq].reshape(NQ, -1, order="F"), w[nq:].reshape(NU_RL, -1, order="F")
    qn = qs[:, ::d]  # the nodes s_k
    cols = _interval_columns(ca.DM(qs), ca.DM(np.roll(qn, -1, axis=1)))
    _, dts, dsps = interval.map(n_int)(cols, us, grid.kappa.T)
    dts, dsps = np.asarray(dts).ravel(), np.asarray(dsps).ravel()
    n, xi, v, beta, psi_dot = qn
    beta_dot, _ = lateral_rates(beta, psi_dot, v, 0.0, vp)  # eq. (beta); M_psi does not enter
    xc, yc, psic = grid.center
    report(1.0, f"done: lap {dts.sum():.3f} s")
    return Raceline(
        s=np.concatenate([[0.0], np.cumsum(dsps[:-1])]),
        x=xc - n * np.sin(psic), y=yc + n * np.cos(psic), psi=psic + xi, v=v,
        kappa=(psi_dot + beta_dot) / v,
        t=np.concatenate([[0.0], np.cumsum(dts[:-1])]),
        n=n, a_x=us[0], beta=beta, psi_dot=psi_dot,
        length_m=float(dsps.sum()), lap_time_s=float(dts.sum()), track=str(track.name),
        params=relevant_params(params), solve_time_s=time.perf_counter() - t_start, status=status,
        iterations=int(stats.get("iter_count", 0)),
        extra={"m_psi": us[1] * M_PSI_SCALE, "s_center": grid.s_nodes},
    )
