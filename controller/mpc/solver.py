"""Online MPC: the paper's FTOCP solved by Gauss-Newton SQP with the HPIPM QP solver.

The problem (cost terms, weights, bounds) comes from `controller.mpc.problem`. How it is
solved is ours:
  * multiple shooting, variables interleaved stage by stage, so HPIPM's Riccati-based
    interior point can exploit the OCP structure;
  * the rate term u_i - u_{i-1} couples stages, so the previous input rides along as three
    extra states (z~ = [z, u_prev], u_prev_{i+1} = u_i) and every cost term is stage-local;
  * the cost is a sum of squares, so the Gauss-Newton Hessian J^T J is exact enough and
    always positive semidefinite: no globalization needed for warm-started real-time
    iterations (a fixed, small number of SQP steps per solve);
  * the QP data (H, g, A, b) of all 35 stages come from one CasADi function, optionally
    compiled to C once and cached (see `controller.mpc.codegen`).

`roll=False` fixes M_theta = 0 through its bounds (the paper's baseline).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from controller.mpc import codegen
from controller.symbolic import BUILD_LOCK
from controller.model import NU, NX, PSI, PSI_DOT, THETA, V, X, Y, theta_star
from controller.mpc.problem import (
    NREF,
    REF_PSI,
    REF_V,
    REF_X,
    REF_Y,
    input_bounds,
    prediction_model,
    input_residuals,
    rate_residuals,
    stage_residuals,
)
from controller.params import MPCParams, Params

NA = NX + NU  # augmented state [z, u_prev]


@dataclass
class MPCSolution:
    """One solve's result. `U[i]` is u_{k+i|k}, `Z[i]` is z_{k+i|k}."""

    U: np.ndarray  # (N, 3)
    Z: np.ndarray  # (N + 1, 8)
    ok: bool
    status: str
    solve_ms: float
    iterations: int
    cost: float = math.nan

    @property
    def u0(self) -> np.ndarray:
        return self.U[0]


def _layout(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the augmented states x~_1..x~_N (n, NA) and inputs u_0..u_{N-1} (n, NU) in w.

    x~_0 is the measurement, a parameter rather than a variable: HPIPM's interior point
    cannot take a variable fixed by equal bounds, and nx_0 = 0 is its native form.
    w = [u_0, x~_1, u_1, ..., x~_{N-1}, u_{N-1}, x~_N].
    """
    stride = NA + NU
    us = np.array([[i * stride + j for j in range(NU)] for i in range(n)])
    xs = np.array([[NU + i * stride + j for j in range(NA)] for i in range(n)])
    return xs, us


def build_qp_function(params: Params, roll: bool = True) -> ca.Function:
    """(w, p) -> (H, g, A, b, cost) of the Gauss-Newton QP in the step dw.

    p = [z_k, u_prev, vec(ref)] with ref the (4, N+1) reference.
    QP: min 1/2 dw' H dw + g' dw  s.t.  A dw = b (linearized shooting gaps, stage order).
    """
    mpc, veh = params.mpc, params.vehicle
    n = mpc.n
    xs, us = _layout(n)
    nw = n * (NA + NU)
    w = ca.SX.sym("w", nw)
    par = ca.SX.sym("p", NA + NREF * (n + 1))
    ref = ca.reshape(par[NA:], NREF, n + 1)
    fd = prediction_model(params, roll)

    def xa(i):
        return par[:NA] if i == 0 else w[xs[i - 1].tolist()]

    res, gaps = [], []
    for i in range(n + 1):
        if i >= 1:  # the stage-0 state term is a constant: z_k is measured
            res.append(stage_residuals(xa(i)[:NX], ref[:, i], mpc, veh))
        if i < n:
            u = w[us[i].tolist()]
            res.append(input_residuals(u, mpc))
            if i >= 1:  # eq. (ftocp_cost): the rate term starts at i = 1
                res.append(rate_residuals(u - xa(i)[NX:], mpc))
            nxt = ca.vertcat(fd(xa(i)[:NX], u), u)
            gaps.append(nxt - xa(i + 1))
    r = ca.vertcat(*res)
    gap = ca.vertcat(*gaps)
    jr = ca.jacobian(r, w)
    h = ca.mtimes(jr.T, jr)
    g = ca.mtimes(jr.T, r)
    a = ca.jacobian(gap, w)
    cost = ca.sumsqr(r)
    return ca.Function("mpc_qp", [w, par], [h, g, a, -gap, cost], ["w", "p"], ["h", "g", "a", "b", "cost"])


class MPC:
    """The paper's MPC, built once, warm-started from the shifted previous solution."""

    def __init__(self, params: Params = Params(), roll: bool = True, compile: bool = True):
        self.params = params
        self.roll = roll
        mpc: MPCParams = params.mpc
        self.n = mpc.n
        self._xs, self._us = _layout(self.n)
        self.nw = self.n * (NA + NU)
        with BUILD_LOCK:
            fun = build_qp_function(params, roll)
            self._qp_data = codegen.compiled(fun) if compile else fun
        opts = {
            "N": self.n,
            "nx": [0] + [NA] * self.n,
            "nu": [NU] * self.n + [0],
            "ng": [0] * (self.n + 1),
            "error_on_fail": False,
            # Unbounded entries become +-inf_bound: HPIPM's default 1e8 ruins the conditioning
            # of its interior point (it then stalls at iter_max); our variables are O(10).
            "inf": 1e4,
            "hpipm": {"mode": mpc.solver.hpipm_mode, "iter_max": 50},
        }
        if mpc.solver.qp_solver != "hpipm":
            opts = {"error_on_fail": False}
        sp = {"h": fun.sparsity_out("h"), "a": fun.sparsity_out("a")}
        with BUILD_LOCK:
            self._qp = ca.conic("mpc_qp_solver", mpc.solver.qp_solver, sp, opts)
        self._lo, self._hi = self._static_bounds(roll)
        self._w: np.ndarray | None = None

    def _static_bounds(self, roll: bool) -> tuple[np.ndarray, np.ndarray]:
        b = self.params.mpc.bounds
        lo = np.full(self.nw, -np.inf)
        hi = np.full(self.nw, np.inf)
        # Eq. (ftocp_vbound) for i >= 1; v_{k|k} is the measurement, not a variable.
        lo[self._xs[:, V]] = b.v_min
        hi[self._xs[:, V]] = b.v_max
        ib = input_bounds(self.params.mpc, roll)
        lo[self._us] = ib.lo
        hi[self._us] = ib.hi
        return lo, hi

    def _speed_bounds(self, v0: float) -> tuple[np.ndarray, np.ndarray]:
        """The bounds, with eq. (ftocp_vbound) eased where the measured speed is outside it: from
        rest (a robot's standing start) v_min is reachable only after v_min / a_x_max, and a
        hard bound on v_{k+1|k} would make every QP infeasible. The eased bound follows 90 % of
        the fastest speed change the a_x bounds allow until it meets the paper's."""
        b, dt = self.params.mpc.bounds, self.params.mpc.dt
        if b.v_min <= v0 <= b.v_max:
            return self._lo, self._hi
        steps = dt * np.arange(1, self.n + 1)
        lo, hi = self._lo.copy(), self._hi.copy()
        lo[self._xs[:, V]] = np.minimum(b.v_min, v0 + 0.9 * b.a_x_max * steps)
        hi[self._xs[:, V]] = np.maximum(b.v_max, v0 + 0.9 * b.a_x_min * steps)
        return lo, hi

    def reset(self) -> None:
        self._w = None

    def _initial_guess(self, z0: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Cold start: states on the reference, slip zero, roll at theta*, inputs zero."""
        w = np.zeros(self.nw)
        dt = self.params.mpc.dt
        psi = np.unwrap(ref[REF_PSI])
        psi = psi + 2 * np.pi * np.round((z0[PSI] - psi[0]) / (2 * np.pi))
        psi_dot = np.gradient(psi, dt)
        for i in range(1, self.n + 1):
            xa = np.zeros(NA)  # the rest (theta_dot, beta, u_prev) starts at zero
            xa[X], xa[Y], xa[PSI], xa[PSI_DOT], xa[V] = ref[REF_X, i], ref[REF_Y, i], psi[i], psi_dot[i], ref[REF_V, i]
            xa[THETA] = theta_star(float(xa[V]), float(xa[PSI_DOT]), self.params.vehicle) if self.roll else 0.0
            w[self._xs[i - 1]] = xa
        return w

    def _shifted(self, w: np.ndarray) -> np.ndarray:
        out = w.copy()
        out[self._xs[:-1].ravel()] = w[self._xs[1:].ravel()]
        out[self._us[:-1].ravel()] = w[self._us[1:].ravel()]
        return out

    def solve(self, z0: np.ndarray, ref: np.ndarray, u_prev: np.ndarray | None = None, shift: bool = True) -> MPCSolution:
        """Solve from measured state z0 with reference ref (4, N+1): rows x_d, y_d, psi_d, v_d.

        u_prev is the command applied last (it seeds u_{k-1} of the rate term's state).
        Never raises on a numerical failure: the returned solution says ok=False.
        """
        t0 = time.perf_counter()
        z0 = np.asarray(z0, dtype=float)
        ref = np.asarray(ref, dtype=float)
        u_prev = np.zeros(NU) if u_prev is None else np.asarray(u_prev, dtype=float)
        if not (np.all(np.isfinite(z0)) and np.all(np.isfinite(ref)) and np.all(np.isfinite(u_prev))):
            return self._failed("non-finite state, reference or previous input", z0, t0)
        cold = self._w is None
        if cold:
            w = self._initial_guess(z0, ref)
        else:
            w = self._shifted(self._w) if shift else self._w.copy()
            # The measured yaw may sit a turn away from the plan's: keep the plan continuous.
            dpsi = z0[PSI] - w[self._xs[0, PSI]]
            w[self._xs[:, PSI]] += 2 * np.pi * np.round(dpsi / (2 * np.pi))
        par = np.concatenate([z0, u_prev, ref.T.ravel()])
        lo, hi = self._speed_bounds(float(z0[V]))
        iters = self.params.mpc.solver.sqp_iters * (4 if cold else 1)
        status, ok, cost = "ok", True, math.nan
        for _ in range(iters):
            h, g, a, b, cost = self._qp_data(w, par)
            try:
                sol = self._qp(h=h, g=g, a=a, lba=b, uba=b, lbx=lo - w, ubx=hi - w)
            except RuntimeError as exc:  # ill-posed data (e.g. non-finite linearization)
                status, ok = f"qp error: {str(exc).splitlines()[-1][:120]}", False
                break
            stats = self._qp.stats()
            dw = np.asarray(sol["x"]).ravel()
            if not stats.get("success", False) or not np.all(np.isfinite(dw)):
                status, ok = f"qp failed: {stats.get('return_status', 'unknown')}", False
                break
            w = w + dw
        if ok:
            self._w = w
        elif cold:
            self._w = None
        U = w[self._us]
        Z = np.vstack([z0, w[self._xs][:, :NX]])
        ms = 1e3 * (time.perf_counter() - t0)
        return MPCSolution(U=U, Z=Z, ok=ok, status=status, solve_ms=ms, iterations=iters, cost=float(cost))

    def _failed(self, status: str, z0: np.ndarray, t0: float) -> MPCSolution:
        return MPCSolution(U=np.zeros((self.n, NU)), Z=np.tile(z0, (self.n + 1, 1)), ok=False, status=status,
                           solve_ms=1e3 * (time.perf_counter() - t0), iterations=0)
