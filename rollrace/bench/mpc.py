"""MPC benchmark: closed-loop solve times on a raceline, against plain IPOPT in the same run."""

from __future__ import annotations

import numpy as np

from controller.laps import solve_time_stats
from controller.loop import run_laps
from controller.mpc.solver import MPC
from controller.mpc.baseline import IpoptMPC
from controller.params import Params
from controller.plants.bicycle import BicyclePlant


def bench_mpc(track, raceline, params: Params = Params(), laps: int = 2, baseline_laps: int = 1) -> dict:
    """Closed loop (bicycle plant, lockstep, roll ON) with our solver, then with IPOPT."""
    fast = run_laps(track, raceline, BicyclePlant(params), params, roll=True, laps=laps, mpc=MPC(params, roll=True))
    # The first solve is a cold start (more SQP iterations); steady state is what matters.
    ms = np.asarray(fast.solve_ms[1:])
    stats = solve_time_stats(ms)
    base = run_laps(track, raceline, BicyclePlant(params), params, roll=True, laps=baseline_laps,
                    mpc=IpoptMPC(params, roll=True))
    base_ms = np.asarray(base.solve_ms[1:])
    base_median = float(np.median(base_ms))
    return {
        "median_ms": stats["median"],
        "p90_ms": stats["p90"],
        "p99_ms": stats["p99"],
        "max_ms": stats["max"],
        "solves": int(len(ms)),
        "deadline_misses": fast.summary["deadline_misses"],
        "solve_failures": fast.summary["solve_failures"],
        "completed_laps": fast.summary["completed_laps"],
        "baseline_median_ms": base_median,
        "baseline_p99_ms": float(np.percentile(base_ms, 99)),
        "baseline_solves": int(len(base_ms)),
        "baseline_failures": base.summary["solve_failures"],
        "speedup": base_median / stats["median"],
        "goals": {"median_ms": 5.0, "p99_ms": 25.0, "deadline_misses": 0, "speedup": 3.0},
    }
