"""Offline minimum-lap-time raceline (sec. raceline): a periodic FTOCP over a closed track.

Formulation (ours; the paper only says "minimize lap time subject to the track and z_dot = f(z, u)"):
  * spatial, along the centerline arc length s, with Frenet states
    q = [n, xi, v, beta, psi_dot]: n lateral offset (left positive), xi = psi - psi_c(s) the
    heading error, and the paper's v, beta, psi_dot; inputs u = [a_x, M_psi];
  * dt/ds = (1 - n kappa) / (v cos(xi + beta)) turns eqs. (kin), (beta), (psi) into
    dq/ds = f(q, u) dt/ds; the cost is the lap time, the integral of dt/ds over one lap;
  * periodic: the state at s = L is the state at s = 0 (the same NLP variables);
  * bounds: v in [v_min, v_max], |a_x| <= a_x_max, |beta| <= beta_max and |psi_dot| <= psi_dot_max
    (the paper's soft thresholds, here hard), and n keeps the robot's half-width off each border.
The roll DOF (theta, theta_dot, M_theta) is left out on purpose: in the paper's model roll is
driven by a_y but does not feed back into the planar eqs. (kin), (beta), (psi), so it cannot
change the minimum-time line; M_theta is not a raceline decision.

Discretization: Radau IIA collocation (RADAU_DEGREE points per interval of ds). The (beta, psi_dot)
pair is stiff (eigenvalues ~ -100/s at 1 m/s, -349/s at 0.3 m/s, i.e. h*lambda ~ -100 per 0.1 m
in s), so an explicit scheme (RK4) is unstable at this step. Trapezoidal and Hermite-Simpson are
A-stable but not L-stable: their amplification tends to -1, a nearly free zig-zag the optimizer
could exploit. Radau IIA is L-stable and of order 2d - 1.

Speed comes from the warm start (`warm_start`): a minimum-curvature path (bounded linear least
squares over n), a forward-backward speed profile under v_max, a_x and v |kappa| <= psi_dot_max,
and beta, psi_dot, M_psi from steady-state cornering. IPOPT then needs a few dozen iterations.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import casadi as ca
import numpy as np
from scipy.optimize import lsq_linear

from controller.model import lateral_coeffs, lateral_rates
from controller.params import Params, to_dict

RADAU_DEGREE = 3  # collocation points per interval (order 2d - 1 = 5)
M_PSI_SCALE = 100.0  # [N m]; the NLP works with M_psi / M_PSI_SCALE (steady cornering needs ~100)
# Small penalty on M_psi jumps between intervals [s / (N m)^2 per interval]: the yaw moment is
# otherwise free (unbounded, eq. psi), which leaves psi_dot bang-bang and the NLP degenerate.
M_PSI_RATE_WEIGHT = 1e-6
XI_MAX = 1.2  # [rad] |heading error| bound that keeps cos(xi + beta) > 0 (dt/ds finite)
WARM_SPEED_MARGIN = 0.97  # warm-start speed profile uses this share of psi_dot_max
NQ, NU_RL = 5, 2
N_, XI, V_, BETA_, PSI_DOT_ = range(5)

Progress = Callable[[float, str], None]


class RacelineError(RuntimeError):
    """A raceline that cannot be computed (solver failure) or loaded (bad file)."""


@dataclass(frozen=True)
class Raceline:
    """Arrays vs the raceline's own arc length s (from 0, endpoint excluded: periodic)."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray  # robot yaw (the paper's psi^d), unwrapped
    v: np.ndarray
    kappa: np.ndarray  # curvature of the raceline path, (psi_dot + beta_dot) / v
    t: np.ndarray  # cumulative time from 0
    n: np.ndarray  # lateral offset from the centerline (left positive)
    a_x: np.ndarray
    beta: np.ndarray
    psi_dot: np.ndarray
    length_m: float
    lap_time_s: float
    track: str
    params: dict
    solve_time_s: float = 0.0
    status: str = "Solve_Succeeded"
    extra: dict = field(default_factory=dict)  # more arrays of the same length (m_psi, s_center)

    ARRAYS = ("s", "x", "y", "psi", "v", "kappa", "t", "n", "a_x", "beta", "psi_dot")

    @property
    def chi(self) -> np.ndarray:
        """Heading of the path tangent (course angle) psi + beta."""
        return self.psi + self.beta

    def interp(self, s) -> dict[str, np.ndarray]:
        """All arrays at arc length(s) s, periodic in s; psi and t continue across laps."""
        s = np.asarray(s, dtype=float)
        laps = np.floor(s / self.length_m)
        sm = s - laps * self.length_m
        s_ext = np.append(self.s, self.length_m)
        turn = 2.0 * math.pi * round((self.psi[-1] - self.psi[0]) / (2.0 * math.pi))
        out: dict[str, np.ndarray] = {"s": s}
        for name in self.ARRAYS[1:] + tuple(self.extra):
            a = getattr(self, name) if name in self.ARRAYS else self.extra[name]
            end = {"psi": a[0] + turn, "t": self.lap_time_s}.get(name, a[0])
            out[name] = np.interp(sm, s_ext, np.append(a, end))
        out["psi"] = out["psi"] + laps * turn
        out["t"] = out["t"] + laps * self.lap_time_s
        return out


# --------------------------------------------------------------------------------------------
# Warm start: pure NumPy functions, one job each.


def _periodic_interp(s, s_grid, values, length):
    return np.interp(np.mod(s, length), np.append(s_grid, length), np.append(values, values[0]))


def min_curvature_offsets(x, y, psi, n_lo, n_hi) -> np.ndarray:
    """Offsets n (left positive) of the closed path P = C + n N with the least squared second
    difference (a curvature proxy), within n_lo <= n <= n_hi. Bounded linear least squares."""
    m = len(x)
    d2 = np.roll(np.eye(m), -1, axis=1) - 2.0 * np.eye(m) + np.roll(np.eye(m), 1, axis=1)
    nx, ny = -np.sin(psi), np.cos(psi)
    a = np.vstack([d2 * nx[None, :], d2 * ny[None, :]])
    b = -np.concatenate([d2 @ x, d2 @ y])
    return lsq_linear(a, b, bounds=(n_lo, n_hi), method="bvls").x


def path_geometry(px, py, psi_ref):
    """(heading chi near psi_ref, curvature, segment lengths to the next point) of a closed polyline."""
    dx, dy = np.roll(px, -1) - px, np.roll(py, -1) - py
    seg = np.hypot(dx, dy)
    cx, cy = np.roll(px, -1) - np.roll(px, 1), np.roll(py, -1) - np.roll(py, 1)
    chi = psi_ref + np.angle(np.exp(1j * (np.arctan2(cy, cx) - psi_ref)))
    dchi = np.angle(np.exp(1j * (np.roll(chi, -1) - np.roll(chi, 1))))
    kappa = dchi / (seg + np.roll(seg, 1))
    return chi, kappa, seg


def speed_profile(v_limit, seg, a_max, a_min) -> np.ndarray:
    """Periodic forward-backward profile: v <= v_limit, v dv/ds in [a_min, a_max] (a_min < 0)."""
    m = len(v_limit)
    k0 = int(np.argmin(v_limit))
    vl, sg = np.roll(v_limit, -k0), np.roll(seg, -k0)
    v = vl.copy()
    for _ in range(2):  # two laps settle the wrap-around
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


# --------------------------------------------------------------------------------------------
# The NLP.


def _radau():
    tau = np.array([0.0] + ca.collocation_points(RADAU_DEGREE, "radau"))
    d = RADAU_DEGREE
    c = np.zeros((d + 1, d + 1))  # c[j, r] = L_j'(tau_r)
    b = np.zeros(d + 1)  # b[j] = integral of L_j over [0, 1]
    for j in range(d + 1):
        poly = np.poly1d([1.0])
        for r in range(d + 1):
            if r != j:
                poly *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        c[j] = np.polyder(poly)(tau)
        b[j] = np.polyint(poly)(1.0)
    return tau, c, b


def _ds_rates(params: Params) -> ca.Function:
    """(q, u, kappa) -> (dq/ds, dt/ds, ds_path/ds): the paper's planar model in s."""
    vp = params.vehicle
    q, u, kap = ca.SX.sym("q", NQ), ca.SX.sym("u", NU_RL), ca.SX.sym("kappa")
    n, xi, v, beta, psi_dot = (q[i] for i in range(NQ))
    a_x, m_psi = u[0], u[1] * M_PSI_SCALE
    dsp = (1.0 - n * kap) / ca.cos(xi + beta)  # path length per centerline length
    dt = dsp / v
    beta_dot, psi_ddot = lateral_rates(beta, psi_dot, v, m_psi, vp)  # eqs. (beta), (psi)
    # eq. (kin) in Frenet coordinates: n' = v sin(xi + beta) dt/ds, xi' = psi_dot dt/ds - kappa
    dq = ca.vertcat(dsp * ca.sin(xi + beta), psi_dot * dt - kap, a_x * dt, beta_dot * dt, psi_ddot * dt)
    return ca.Function("rates", [q, u, kap], [dq, dt, dsp])


@dataclass
class _Problem:
    solver: Any
    lbx: np.ndarray
    ubx: np.ndarray
    n_int: int
    h: float
    kappa_c: np.ndarray  # (N, d+1) centerline curvature at the collocation points
    interval: ca.Function  # per-interval (dt, ds_path) for post-processing


def _build(n_int: int, h: float, kappa_c, n_lo, n_hi, params: Params, callback=None) -> _Problem:
    """Collocation NLP. Columns of Q: (k, j) -> k d + j, j = 0 the node s_k, j >= 1 interior
    Radau points; the interval's last point is the next node (periodic: node N = node 0)."""
    d = RADAU_DEGREE
    tau, c, b = _radau()
    rates = _ds_rates(params)
    xs = [ca.SX.sym(f"q{j}", NQ) for j in range(d + 1)]
    u, kap = ca.SX.sym("u", NU_RL), ca.SX.sym("kap", d + 1)
    defects, dt, dsp = [], 0, 0
    for r in range(1, d + 1):
        dq, dtr, dspr = rates(xs[r], u, kap[r])
        defects.append(sum(c[j, r] * xs[j] for j in range(d + 1)) - h * dq)
        dt += h * b[r] * dtr
        dsp += h * b[r] * dspr
    interval = ca.Function("interval", [ca.horzcat(*xs), u, kap], [ca.vertcat(*defects), dt, dsp])

    q = ca.SX.sym("Q", NQ, n_int * d)
    uu = ca.SX.sym("U", NU_RL, n_int)
    nodes = q[:, [((k + 1) % n_int) * d for k in range(n_int)]]
    cols = [ca.horzcat(q[:, k * d:(k + 1) * d], nodes[:, k]) for k in range(n_int)]
    qq = ca.horzcat(*cols)  # (NQ, N (d+1))
    mapped = interval.map(n_int)
    g, dts, _ = mapped(qq, uu, ca.DM(kappa_c.T))
    du = uu[1, :] - uu[1, [n_int - 1] + list(range(n_int - 1))]
    f = ca.sum2(dts) + M_PSI_RATE_WEIGHT * M_PSI_SCALE**2 * ca.sumsqr(du)
    w = ca.veccat(q, uu)
    nlp = {"x": w, "f": f, "g": ca.vec(g)}
    rl = params.raceline
    opts = {
        "expand": True,
        "print_time": False,
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "ipopt.max_iter": rl.max_iter,
        "ipopt.tol": rl.tol,
        "ipopt.mu_init": 1e-3,
    }
    if callback is not None:
        opts["iteration_callback"] = callback
    solver = ca.nlpsol("raceline", "ipopt", nlp, opts)

    mpc = params.mpc
    lo = np.array([0, -XI_MAX, mpc.bounds.v_min, -mpc.soft.beta_max, -mpc.soft.psi_dot_max])
    hi = np.array([0, XI_MAX, mpc.bounds.v_max, mpc.soft.beta_max, mpc.soft.psi_dot_max])
    qlo, qhi = np.tile(lo[:, None], (1, n_int * d)), np.tile(hi[:, None], (1, n_int * d))
    qlo[N_], qhi[N_] = n_lo, n_hi
    ulo = np.tile([[mpc.bounds.a_x_min], [-np.inf]], (1, n_int))
    uhi = np.tile([[mpc.bounds.a_x_max], [np.inf]], (1, n_int))
    lbx = np.concatenate([qlo.ravel(order="F"), ulo.ravel(order="F")])
    ubx = np.concatenate([qhi.ravel(order="F"), uhi.ravel(order="F")])
    return _Problem(solver, lbx, ubx, n_int, h, kappa_c, interval)


class _IterationCallback(ca.Callback):
    """IPOPT iteration callback: reports (iteration, objective) to a progress function."""

    def __init__(self, nx: int, ng: int, report: Callable[[int, float], None]):
        ca.Callback.__init__(self)
        self.nx, self.ng, self.report, self.iteration = nx, ng, report, 0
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
        name = ca.nlpsol_out(i)
        size = {"f": 1, "x": self.nx, "lam_x": self.nx, "g": self.ng, "lam_g": self.ng, "p": 0, "lam_p": 0}[name]
        return ca.Sparsity.dense(size, 1)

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
        "method": {
            "formulation": "spatial-frenet",
            "collocation": f"radau-{RADAU_DEGREE}",
            "m_psi_rate_weight": M_PSI_RATE_WEIGHT,
            "xi_max": XI_MAX,
        },
    }


def optimize_raceline(track, params: Params = Params(), progress: Progress | None = None,
                      initial_guess: str = "warm") -> Raceline:
    """Minimum-lap-time raceline of a closed `track` (see the module docstring).

    `track` needs name, s, w_left, w_right, length_m and interp(s) -> (x, y, psi, kappa)
    (controller.track.Track). `progress(fraction, message)` is called per phase and per IPOPT
    iteration. `initial_guess`: "warm" (min-curvature path + speed profile) or "naive"
    (centerline at constant speed, for benchmarking the warm start).
    """
    report = progress or (lambda fraction, message: None)
    t_start = time.perf_counter()
    vp, b, soft = params.vehicle, params.mpc.bounds, params.mpc.soft
    d = RADAU_DEGREE
    tau = _radau()[0]
    length = float(track.length_m)
    n_int = max(8, int(round(length / params.raceline.ds)))
    h = length / n_int
    s_nodes = np.arange(n_int) * h
    s_pts = s_nodes[:, None] + tau[None, :] * h  # (N, d+1), last column = next node
    kappa_c = np.asarray(track.interp(s_pts.ravel())[3], dtype=float).reshape(n_int, d + 1)
    s_cols = s_pts[:, :d].ravel()  # the columns of Q, in order
    half = 0.5 * vp.robot_width_m
    ts, wl, wr = np.asarray(track.s), np.asarray(track.w_left), np.asarray(track.w_right)
    n_hi = _periodic_interp(s_cols, ts, wl, length) - half
    n_lo = half - _periodic_interp(s_cols, ts, wr, length)
    if np.any(n_hi <= n_lo):
        raise RacelineError(f"track {track.name!r} is narrower than the robot ({vp.robot_width_m} m) somewhere")

    report(0.0, "warm start")
    xc, yc, psic, _ = (np.asarray(a, dtype=float) for a in track.interp(s_nodes))
    q0, u0 = (_warm_guess if initial_guess == "warm" else _naive_guess)(
        xc, yc, psic, n_lo[::d], n_hi[::d], params)
    # interior collocation points: linear interpolation between the nodes
    q_next = np.roll(q0, -1, axis=1)
    q_full = np.stack([q0 + tj * (q_next - q0) for tj in tau[:d]], axis=2).reshape(NQ, n_int * d)
    q_full[N_] = np.clip(q_full[N_], n_lo, n_hi)

    report(0.05, "building NLP")
    ng = NQ * d * n_int
    nx = q_full.size + u0.size

    def on_iteration(it, f):
        report(0.1 + 0.85 * (1.0 - math.exp(-it / 25.0)), f"IPOPT iteration {it}: lap {f:.3f} s")

    callback = _IterationCallback(nx, ng, on_iteration) if progress is not None else None
    prob = _build(n_int, h, kappa_c, n_lo, n_hi, params, callback)
    w0 = np.concatenate([q_full.ravel(order="F"), u0.ravel(order="F")])
    report(0.1, "solving (IPOPT)")
    sol = prob.solver(x0=w0, lbx=prob.lbx, ubx=prob.ubx, lbg=0.0, ubg=0.0)
    stats = prob.solver.stats()
    status = str(stats.get("return_status", "unknown"))
    if not stats.get("success", False):
        raise RacelineError(f"IPOPT failed on track {track.name!r}: {status} after "
                            f"{stats.get('iter_count', '?')} iterations")
    w = np.asarray(sol["x"]).ravel()
    q = w[:q_full.size].reshape(NQ, n_int * d, order="F")
    u = w[q_full.size:].reshape(NU_RL, n_int, order="F")
    qn = q[:, ::d]  # nodes
    cols = np.concatenate([q.reshape(NQ, n_int, d), np.roll(qn, -1, axis=1)[:, :, None]], axis=2)
    _, dts, dsps = prob.interval.map(n_int)(cols.reshape(NQ, -1), u, kappa_c.T)
    dts, dsps = np.asarray(dts).ravel(), np.asarray(dsps).ravel()

    n, xi, v, beta, psi_dot = qn
    beta_dot, _ = lateral_rates(beta, psi_dot, v, 0.0, vp)
    report(1.0, f"done: lap {dts.sum():.3f} s")
    return Raceline(
        s=np.concatenate([[0.0], np.cumsum(dsps[:-1])]),
        x=xc - n * np.sin(psic), y=yc + n * np.cos(psic), psi=psic + xi, v=v,
        kappa=(psi_dot + beta_dot) / v,
        t=np.concatenate([[0.0], np.cumsum(dts[:-1])]),
        n=n, a_x=u[0], beta=beta, psi_dot=psi_dot,
        length_m=float(dsps.sum()), lap_time_s=float(dts.sum()), track=str(track.name),
        params=relevant_params(params), solve_time_s=time.perf_counter() - t_start, status=status,
        extra={"m_psi": u[1] * M_PSI_SCALE, "s_center": s_nodes.copy()},
    )


def _warm_guess(xc, yc, psic, n_lo, n_hi, params: Params):
    """Node states (NQ, N) and inputs (2, N): min-curvature path, speed profile, steady state."""
    vp, b, soft = params.vehicle, params.mpc.bounds, params.mpc.soft
    margin = np.minimum(0.02, 0.25 * (n_hi - n_lo))
    n = min_curvature_offsets(xc, yc, psic, n_lo + margin, n_hi - margin)
    px, py = xc - n * np.sin(psic), yc + n * np.cos(psic)
    chi, kappa, seg = path_geometry(px, py, psic)
    with np.errstate(divide="ignore"):
        v_limit = np.minimum(b.v_max, WARM_SPEED_MARGIN * soft.psi_dot_max / np.abs(kappa))
    v = speed_profile(np.maximum(v_limit, b.v_min), seg, b.a_x_max, b.a_x_min)
    a_x = np.clip((np.roll(v, -1) ** 2 - v**2) / (2.0 * seg), b.a_x_min, b.a_x_max)
    psi_dot = np.clip(v * kappa, -soft.psi_dot_max, soft.psi_dot_max)
    beta, m_psi = steady_lateral(v, psi_dot, vp)
    beta = np.clip(beta, -soft.beta_max, soft.beta_max)
    xi = chi - beta - psic
    return np.vstack([n, xi, v, beta, psi_dot]), np.vstack([a_x, m_psi / M_PSI_SCALE])


def _naive_guess(xc, yc, psic, n_lo, n_hi, params: Params):
    """Centerline at a constant speed, no slip, no yaw rate (the baseline the warm start beats)."""
    b = params.mpc.bounds
    m = len(xc)
    v = np.full(m, min(max(1.0, b.v_min), b.v_max))
    z = np.zeros(m)
    return np.vstack([np.clip(z, n_lo, n_hi), z, v, z, z]), np.vstack([z, z])
