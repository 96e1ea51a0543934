"""Percentiles of a run's timing series: MPC solve times, loop lateness, plan age [ms]."""

from __future__ import annotations

from typing import Sequence

import numpy as np


def solve_time_stats(solve_ms: Sequence[float] | np.ndarray) -> dict[str, float | None]:
    """Median, 90th and 99th percentile and maximum MPC solve time [ms].

    Non-finite entries (a step without a solve) are left out so the result stays valid JSON.
    """
    x = np.asarray(solve_ms, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"median": None, "p90": None, "p99": None, "max": None}
    return {
        "median": float(np.median(x)),
        "p90": float(np.percentile(x, 90)),
        "p99": float(np.percentile(x, 99)),
        "max": float(np.max(x)),
    }


def timing_stats(values_ms: Sequence[float] | np.ndarray) -> dict[str, float | None]:
    """Median, 99th percentile and maximum of a loop timing series [ms] (lateness, plan age).

    Non-finite entries (a tick before the first plan acts, a clock that has no lateness) are
    left out; all None when nothing is left.
    """
    x = np.asarray(values_ms, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.median(x)), "p99": float(np.percentile(x, 99)), "max": float(np.max(x))}
