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

Warm start (`warm_guess`): a minimum-curvature path (box-constrained QP over n), a periodic
forward-backward speed profile under v_max, a_x and v |kappa| <= psi_dot_max, and beta, psi_dot,
M_psi from steady cornering. Measured on the L-track (`controller.bench_raceline`): it takes 2 ms
and saves IPOPT only 2 of ~28 iterations over a naive centerline guess, because this NLP is
benign; ~70% of the ~0.4 s is CasADi building the derivatives, ~25% the IPOPT iterations.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np
from scipy import sparse

from controller.model import lateral_coeffs, lateral_rates
from controller.symbolic import BUILD_LOCK
from controller.params import Params, to_dict

# Collocation points per interval. On the L-track at ds = 0.1 m, d = 2 (order 3) gave 7.576 s in
# 0.4 s and d = 3 gave 7.601 s in 0.7 s; both tend to 7.55 s as ds -> 0 (inputs are constant per
# interval, so bang-bang switches cost first-order accuracy whatever the degree).
RADAU_DEGREE = 2
M_PSI_SCALE = 100.0  # [N m]; the NLP works with M_psi / M_PSI_SCALE (steady cornering needs ~50-150)
XI_MAX = 1.2  # [rad] |heading error| bound keeping cos(xi + beta) > 0 (dt/ds finite)
WARM_SPEED_MARGIN = 0.97  # the warm-start speed profile uses this share of psi_dot_max
IPOPT_OPTIONS: dict[str, Any] = {"ipopt.mu_init": 1e-3}
NQ, NU_RL = 5, 2
N_, XI, V_, BETA_, PSI_DOT_ = range(NQ)

Progress = Callable[[float, str], None]


class RacelineError(RuntimeError):
    """A raceline that cannot be computed (solver failure) or loaded (bad file)."""


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no truth value
class Raceline:
    """Arrays vs the raceline's own arc length s (from 0, endpoint excluded: periodic)."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray  # robot yaw (the paper's psi^d), unwrapped; the path tangent is psi + beta
    v: np.ndarray
    kappa: np.ndarray  # curvature of the raceline path, (psi_dot + beta_dot) / v = a_y / v^2
    t: np.ndarray  # cumulative time from 0
    n: np.ndarray  # lateral offset from the centerline (left positive)
    a_x: np.ndarray  # input over [s_k, s_k+1)
    beta: np.ndarray
    psi_dot: np.ndarray
    length_m: float
    lap_time_s: float
    track: str
    params: dict
    solve_time_s: float = 0.0
    status: str = "Solve_Succeeded"
    iterations: int = 0
    extra: dict = field(default_factory=dict)  # more arrays of the same length (m_psi, s_center)

    ARRAYS = ("s", "x", "y", "psi", "v", "kappa", "t", "n", "a_x", "beta", "psi_dot")

    @property
    def chi(self) -> np.ndarray:
        """Heading of the path tangent (course angle), psi + beta."""
        return self.psi + self.beta

    @property
    def turn(self) -> float:
        """Heading gained per lap (2 pi per net left turn)."""
        return 2.0 * math.pi * round((self.psi[-1] - self.psi[0]) / (2.0 * math.pi))

    def interp(self, s) -> dict[str, np.ndarray]:
        """All arrays (and chi) at arc length(s) s, periodic; psi and t continue across laps."""
        s = np.asarray(s, dtype=float)
        laps = np.floor(s / self.length_m)
        sm = s - laps * self.length_m
        s_ext = np.append(self.s, self.length_m)
        out: dict[str, np.ndarray] = {"s": s}
        for name in self.ARRAYS[1:] + tuple(self.extra):
            a = getattr(self, name) if name in self.ARRAYS else np.asarray(self.extra[name])
            end = {"psi": a[0] + self.turn, "t": self.lap_time_s}.get(name, a[0])
            out[name] = np.interp(sm, s_ext, np.append(a, end))
        out["psi"] = out["psi"] + laps * self.turn
        out["t"] = out["t"] + laps * self.lap_time_s
        out["chi"] = out["psi"] + out["beta"]
        return out


# --- warm start: pure NumPy functions, one job each ------------------------------------------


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
    """Node states (NQ, N) and inputs (2, N): min-curvature path, speed profile, steady state."""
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
    return np.vstack([n, chi - beta - psic, v, beta, psi_dot]), np.vstack([a_x, m_psi / M_PSI_SCALE])


def naive_guess(xc, yc, psic, n_lo, n_hi, params: Params):
    """Centerline at 1 m/s, no slip, no yaw rate: the baseline the warm start is measured against."""
    b = params.mpc.bounds
    z = np.zeros(len(xc))
    v = np.full(len(xc), min(max(1.0, b.v_min), b.v_max))
    return np.vstack([np.clip(z, n_lo, n_hi), z, v, z, z]), np.vstack([z, z])


# --- the NLP ---------------------------------------------------------------------------------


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
class _Grid:
    """The track sampled for the NLP: N intervals of h, Radau points s_k + tau_j h."""

    n_int: int
    h: float
    s_nodes: np.ndarray  # (N,)
    kappa: np.ndarray  # (N, d+1) centerline curvature at the points; column d is the next node
    n_lo: np.ndarray  # (N d,) bounds on n at the columns of Q
    n_hi: np.ndarray
    center: tuple  # (x, y, psi) of the centerline at the nodes


def _grid(track, params: Params) -> _Grid:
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
    return _Grid(n_int, h, s_nodes, kappa, n_lo, n_hi, center)


def _solver(grid: _Grid, params: Params, callback) -> tuple[Any, ca.Function]:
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


def _initial_point(guess: str, grid: _Grid, params: Params) -> np.ndarray:
    d = RADAU_DEGREE
    make = warm_guess if guess == "warm" else naive_guess
    q0, u0 = make(*grid.center, grid.n_lo[::d], grid.n_hi[::d], params)
    q_next = np.roll(q0, -1, axis=1)  # interior points: linear between the nodes
    q = np.stack([q0 + tj * (q_next - q0) for tj in _radau()[0][:d]], axis=2).reshape(NQ, -1)
    q[N_] = np.clip(q[N_], grid.n_lo, grid.n_hi)
    return np.concatenate([q.ravel("F"), u0.ravel("F")])


def _variable_bounds(grid: _Grid, params: Params):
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
    grid = _grid(track, params)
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
