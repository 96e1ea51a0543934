"""Lap segmentation: completed timed laps from time and unwrapped progress."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from controller.laps.columns import LapsError


@dataclass(frozen=True)
class Lap:
    """One completed lap; samples [i_start, i_end) have t_start <= t < t_end."""

    lap: int  # 1-based
    t_start: float
    t_end: float
    time_s: float
    i_start: int
    i_end: int


def segment_laps(t: np.ndarray, progress_m: np.ndarray, length_m: float, out_laps: int = 0) -> list[Lap]:
    """Completed timed laps: lap k ends when progress first reaches (out_laps + k) * length_m.

    Progress is unwrapped arc length from the start/finish line, so the run starts at
    progress 0 and the first lap (the out-lap when out_laps is 1) starts at t[0]; out-laps are
    driven but not returned, and timed laps are numbered from 1. Noise can make progress dip
    backwards; the running maximum counts each crossing once, the first time. The crossing time
    is interpolated linearly between the two samples around it, so lap times are not quantized
    to 20 ms.
    """
    t = np.asarray(t, dtype=float)
    p = np.asarray(progress_m, dtype=float)
    if t.ndim != 1 or p.shape != t.shape:
        raise LapsError(f"t and progress_m must be 1-D of equal length, got {t.shape} and {p.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise LapsError("t and progress_m must be finite")
    if not (isinstance(length_m, (int, float)) and math.isfinite(length_m) and length_m > 0):
        raise LapsError(f"track length must be a positive number, got {length_m!r}")
    if isinstance(out_laps, bool) or not isinstance(out_laps, int) or out_laps < 0:
        raise LapsError(f"out_laps must be a non-negative integer, got {out_laps!r}")
    if len(t) == 0:
        return []
    if np.any(np.diff(t) <= 0):
        raise LapsError("telemetry time t must be strictly increasing")

    p_max = np.maximum.accumulate(p)  # monotone, so a dip never re-crosses a line
    n_laps = int(np.floor(p_max[-1] / length_m))
    while n_laps > 0 and n_laps * length_m > p_max[-1]:  # floor of a rounded quotient
        n_laps -= 1
    crossings = [float(t[0])]
    for k in range(1, n_laps + 1):
        line = k * length_m
        # First sample at or past the line; the one before it is still short of it.
        j = int(np.searchsorted(p_max, line, side="left"))
        if j == 0:
            crossings.append(float(t[0]))
            continue
        frac = (line - p[j - 1]) / (p[j] - p[j - 1])
        crossings.append(float(t[j - 1] + frac * (t[j] - t[j - 1])))

    laps = []
    for k in range(out_laps + 1, n_laps + 1):
        t_start, t_end = crossings[k - 1], crossings[k]
        laps.append(
            Lap(
                lap=k - out_laps,
                t_start=t_start,
                t_end=t_end,
                time_s=t_end - t_start,
                i_start=int(np.searchsorted(t, t_start, side="left")),
                i_end=int(np.searchsorted(t, t_end, side="left")),
            )
        )
    return laps


def in_laps(n: int, laps: Sequence[Lap]) -> np.ndarray:
    """Boolean mask of the samples that lie inside the given laps."""
    mask = np.zeros(n, dtype=bool)
    for lap in laps:
        if not (0 <= lap.i_start <= lap.i_end <= n):
            raise LapsError(f"lap {lap.lap} sample range [{lap.i_start}, {lap.i_end}) is outside the telemetry")
        mask[lap.i_start : lap.i_end] = True
    return mask
