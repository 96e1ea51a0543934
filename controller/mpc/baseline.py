"""Baseline solver for benchmarks: the same FTOCP as a plain CasADi Opti + IPOPT build.

This is what a straightforward implementation of the paper looks like (full-space NLP,
exact Hessian, warm start from the previous solution). `rollrace bench mpc` measures our
solver against it in the same process.
"""

from __future__ import annotations

import math
import time

import casadi as ca
import numpy as np

from controller.model import NU, NX
from controller.mpc.solver import MPCSolution
from controller.mpc.problem import (
    NREF,
    input_bounds,
    prediction_model,
    input_residuals,
    rate_residuals,
    stage_residuals,
)
from controller.params import Params
from controller.symbolic import BUILD_LOCK


class IpoptMPC:
    def __init__(self, params: Params = Params(), roll: bool = True):
        with BUILD_LOCK:
            self._build(params, roll)

    def _build(self, params: Params, roll: bool) -> None:
        mpc, veh = params.mpc, params.vehicle
        self.params, self.n = params, mpc.n
        n = mpc.n
        opti = ca.Opti()
        X = opti.variable(NX, n + 1)
        U = opti.variable(NU, n)
        z0 = opti.parameter(NX)
        u_prev = opti.parameter(NU)
        ref = opti.parameter(NREF, n + 1)
        fd = prediction_model(params, roll)
        cost = 0
        for i in range(n + 1):
            if i >= 1:
                cost += ca.sumsqr(stage_residuals(X[:, i], ref[:, i], mpc, veh))
            if i < n:
                cost += ca.sumsqr(input_residuals(U[:, i], mpc))
                if i >= 1:
                    cost += ca.sumsqr(rate_residuals(U[:, i] - U[:, i - 1], mpc))
                opti.subject_to(X[:, i + 1] == fd(X[:, i], U[:, i]))
        opti.subject_to(X[:, 0] == z0)
        b = mpc.bounds
        opti.subject_to(opti.bounded(b.v_min, X[6, 1:], b.v_max))
        ib = input_bounds(mpc, roll)
        opti.subject_to(opti.bounded(ib.lo[0], U[0, :], ib.hi[0]))
        opti.subject_to(opti.bounded(ib.lo[2], U[2, :], ib.hi[2]))
        opti.minimize(cost)
        opti.solver("ipopt", {"expand": True, "print_time": False},
                    {"print_level": 0, "sb": "yes", "max_iter": mpc.solver.ipopt_max_iter, "warm_start_init_point": "no"})
        self._opti, self._X, self._U, self._z0, self._uprev, self._ref = opti, X, U, z0, u_prev, ref
        self._guess: tuple[np.ndarray, np.ndarray] | None = None

    def reset(self) -> None:
        self._guess = None

    def solve(self, z0, ref, u_prev=None) -> MPCSolution:
        t0 = time.perf_counter()
        opti = self._opti
        z0 = np.asarray(z0, dtype=float)
        opti.set_value(self._z0, z0)
        opti.set_value(self._uprev, np.zeros(NU) if u_prev is None else u_prev)
        opti.set_value(self._ref, ref)
        if self._guess is None:
            xg = np.tile(z0[:, None], (1, self.n + 1))
            xg[0:2] = ref[0:2]
            opti.set_initial(self._X, xg)
            opti.set_initial(self._U, np.zeros((NU, self.n)))
        else:
            xg, ug = self._guess
            opti.set_initial(self._X, np.hstack([xg[:, 1:], xg[:, -1:]]))
            opti.set_initial(self._U, np.hstack([ug[:, 1:], ug[:, -1:]]))
        try:
            sol = opti.solve()
            ok, status = True, "ok"
            X, U = sol.value(self._X), sol.value(self._U)
            cost = float(sol.value(opti.f))
        except RuntimeError as exc:
            ok, status = False, f"ipopt failed: {exc}".splitlines()[0][:120]
            X, U = opti.debug.value(self._X), opti.debug.value(self._U)
            cost = math.nan
        if ok:
            self._guess = (X, U)
        stats = opti.stats()
        return MPCSolution(U=np.asarray(U).T, Z=np.asarray(X).T, ok=ok, status=status,
                           solve_ms=1e3 * (time.perf_counter() - t0), iterations=int(stats.get("iter_count", 0)), cost=cost)
