"""The paper's lap metrics (Table 'Baseline vs. active roll control'): per lap, per run, and
mean |LTR| at matched |a_y| between two runs.

These need only `v`, `a_y`, `ltr` and `cte`; every output is plain floats or None, never NaN.
"""

from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from controller.laps.columns import LapsError, columns
from controller.laps.segment import Lap, in_laps


def _abs_mean(x: np.ndarray) -> float:
    return float(np.mean(np.abs(x)))


def _abs_max(x: np.ndarray) -> float:
    return float(np.max(np.abs(x)))


# The results table, one named row each: (key, label as in the paper, column, statistic).
# Lateral acceleration, CTE and LTR are signed (left/right corners), so the table reports
# magnitudes; the mean of signed a_y would be near zero on a closed track. LTR is not a row
# of the paper's table but is the quantity the paper's roll control acts on.
Row = tuple[str, str, str, Callable[[np.ndarray], float]]
SAMPLE_METRICS: tuple[Row, ...] = (
    ("mean_speed_mps", "Mean speed [m/s]", "v", lambda x: float(np.mean(x))),
    ("peak_speed_mps", "Peak speed [m/s]", "v", lambda x: float(np.max(x))),
    ("mean_lateral_accel_mps2", "Mean lateral accel. [m/s^2]", "a_y", _abs_mean),
    ("peak_lateral_accel_mps2", "Peak lateral accel. [m/s^2]", "a_y", _abs_max),
    ("mean_abs_cte_m", "Mean |CTE| [m]", "cte", _abs_mean),
    ("peak_abs_cte_m", "Peak |CTE| [m]", "cte", _abs_max),
    ("mean_abs_ltr", "Mean |LTR| [-]", "ltr", _abs_mean),
    ("peak_abs_ltr", "Peak |LTR| [-]", "ltr", _abs_max),
)
LAP_TIME_METRICS: tuple[tuple[str, str], ...] = (
    ("mean_lap_time_s", "Mean lap time [s]"),
    ("fastest_lap_s", "Fastest lap [s]"),
    ("slowest_lap_s", "Slowest lap [s]"),
)
# Keys of `summarize` in the paper's row order (completed_laps last, not a compared metric).
METRIC_KEYS: tuple[str, ...] = tuple(k for k, _ in LAP_TIME_METRICS) + tuple(r[0] for r in SAMPLE_METRICS)
METRIC_LABELS: dict[str, str] = dict(LAP_TIME_METRICS) | {r[0]: r[1] for r in SAMPLE_METRICS}
METRIC_COLUMNS: tuple[str, ...] = ("v", "a_y", "cte", "ltr")


def _sample_stats(cols: Mapping[str, np.ndarray], index: np.ndarray | slice) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for key, _, column, stat in SAMPLE_METRICS:
        x = cols[column][index]
        out[key] = stat(x) if len(x) else None
    return out


def lap_table(samples: Mapping[str, Any], laps: Sequence[Lap]) -> list[dict[str, Any]]:
    """One row per lap: lap time and the per-sample metrics over the lap's samples."""
    cols = columns(samples, METRIC_COLUMNS)
    n = len(cols["v"])
    in_laps(n, laps)  # validates the index ranges
    return [
        {"lap": lap.lap, "time_s": lap.time_s} | _sample_stats(cols, slice(lap.i_start, lap.i_end))
        for lap in laps
    ]


def summarize(samples: Mapping[str, Any], laps: Sequence[Lap]) -> dict[str, Any]:
    """The paper's results table (+ LTR) for one run, over the samples of completed laps.

    With no completed lap there is no lap time (None) and the sample metrics fall back to
    the whole run, so a crashed or short run still reports how it drove.
    """
    cols = columns(samples, METRIC_COLUMNS)
    n = len(cols["v"])
    times = np.array([lap.time_s for lap in laps], dtype=float)
    if len(laps):
        index: np.ndarray | slice = in_laps(n, laps)
        lap_times = {
            "mean_lap_time_s": float(np.mean(times)),
            "fastest_lap_s": float(np.min(times)),
            "slowest_lap_s": float(np.max(times)),
        }
    else:
        index = slice(None)
        lap_times = dict.fromkeys(k for k, _ in LAP_TIME_METRICS)
    return lap_times | _sample_stats(cols, index) | {"completed_laps": len(laps)}


def _masked(samples: Mapping[str, Any], laps: Sequence[Lap] | None) -> tuple[np.ndarray, np.ndarray]:
    """(|a_y|, |LTR|) of the samples inside `laps` (all samples when laps is None)."""
    cols = columns(samples, ("a_y", "ltr"))
    a_y, ltr = np.abs(cols["a_y"]), np.abs(cols["ltr"])
    if laps is None:
        return a_y, ltr
    mask = in_laps(len(a_y), laps)
    return a_y[mask], ltr[mask]


def _occupied(ay: np.ndarray, ltr: np.ndarray, bin_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin index, samples, sum of |LTR|) of each bin of width `bin_width` that holds a sample,
    ascending; indices past 2^62 (|a_y| beyond any physics) share the last one."""
    with np.errstate(over="ignore"):  # 1e308 / 0.2 is inf, then the last index: as meant
        k = np.floor(np.minimum(ay / bin_width, 2.0 ** 62)).astype(np.int64)  # finite: columns() checked
    keys, inverse, counts = np.unique(k, return_inverse=True, return_counts=True)
    return keys, counts, np.bincount(inverse, weights=ltr, minlength=len(keys))


def ltr_bins(
    samples_a: Mapping[str, Any],
    samples_b: Mapping[str, Any],
    bin_width: float,
    min_samples: int,
    laps_a: Sequence[Lap] | None = None,
    laps_b: Sequence[Lap] | None = None,
) -> list[dict[str, Any]]:
    """Mean |LTR| of two runs at matched |a_y| (the paper's 'LTR reduced by up to 44%').

    |a_y| is binned into [0, w), [w, 2w), ...; a bin is kept only when both runs have at
    least `min_samples` samples in it, so a few samples in a rarely reached bin cannot make
    the headline number. reduction_pct = 100 (ltr_b - ltr_a) / ltr_b: positive when the
    candidate a (roll ON) loads its wheels more evenly than the baseline b (roll OFF).
    """
    if not (isinstance(bin_width, (int, float)) and math.isfinite(bin_width) and bin_width > 0):
        raise LapsError(f"LTR bin width must be a positive number, got {bin_width!r}")
    if isinstance(min_samples, bool) or not isinstance(min_samples, int) or min_samples < 1:
        raise LapsError(f"LTR bin minimum sample count must be a positive integer, got {min_samples!r}")
    ay_a, ltr_a = _masked(samples_a, laps_a)
    ay_b, ltr_b = _masked(samples_b, laps_b)
    # Only the bins that hold samples are made: a run whose |a_y| reached 2.4e8 once asked for
    # 1.2e9 empty bins (minutes of CPU, 147 GB of address space); now the work is bounded by the
    # sample count whatever the values.
    keys_a, count_a, sum_a = _occupied(ay_a, ltr_a, bin_width)
    keys_b, count_b, sum_b = _occupied(ay_b, ltr_b, bin_width)
    common = np.intersect1d(keys_a[count_a >= min_samples], keys_b[count_b >= min_samples])
    ia, ib = np.searchsorted(keys_a, common), np.searchsorted(keys_b, common)

    bins = []
    for k, i, j in zip(common.tolist(), ia.tolist(), ib.tolist()):
        mean_a = float(sum_a[i] / count_a[i])
        mean_b = float(sum_b[j] / count_b[j])
        bins.append(
            {
                "ay_lo": k * bin_width,
                "ay_hi": (k + 1) * bin_width,
                "n_a": int(count_a[i]),
                "n_b": int(count_b[j]),
                "ltr_a": mean_a,
                "ltr_b": mean_b,
                "reduction_pct": 100.0 * (mean_b - mean_a) / mean_b if mean_b > 0 else None,
            }
        )
    return bins
