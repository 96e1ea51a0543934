"""Lap segmentation and the paper's lap metrics (Table 'Baseline vs. active roll control').

Pure functions, NumPy in and out, one job each. A run's telemetry is a dict of equal-length
1-D columns sampled at 50 Hz; these functions need only `t`, `progress_m`, `v`, `a_y`, `ltr`
and `cte`. Every output is JSON-ready: plain floats or None, never NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from controller.params import LapParams


class LapsError(ValueError):
    """Telemetry or a run file that metrics cannot be computed from."""


@dataclass(frozen=True)
class Lap:
    """One completed lap; samples [i_start, i_end) have t_start <= t < t_end."""

    lap: int  # 1-based
    t_start: float
    t_end: float
    time_s: float
    i_start: int
    i_end: int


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


def _column(samples: Mapping[str, Any], name: str, n: int | None = None) -> np.ndarray:
    """Column `name` as a finite 1-D float array (of length n when given), else LapsError."""
    if name not in samples:
        raise LapsError(f"telemetry has no '{name}' column")
    x = np.asarray(samples[name])
    if x.ndim != 1 or x.dtype.kind not in "biuf":
        raise LapsError(f"telemetry column '{name}' must be a 1-D list of numbers")
    x = x.astype(float)
    if not np.all(np.isfinite(x)):
        raise LapsError(f"telemetry column '{name}' has non-finite values")
    if n is not None and len(x) != n:
        raise LapsError(f"telemetry column '{name}' has {len(x)} samples, expected {n}")
    return x


def _columns(samples: Mapping[str, Any], names: Sequence[str]) -> dict[str, np.ndarray]:
    if not isinstance(samples, Mapping):
        raise LapsError("telemetry must be a mapping of column name to samples")
    n = len(_column(samples, names[0]))
    return {name: _column(samples, name, n) for name in names}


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


def _sample_stats(cols: Mapping[str, np.ndarray], index: np.ndarray | slice) -> dict[str, float | None]:
    out: dict[str, float | None] = {}
    for key, _, column, stat in SAMPLE_METRICS:
        x = cols[column][index]
        out[key] = stat(x) if len(x) else None
    return out


def in_laps(n: int, laps: Sequence[Lap]) -> np.ndarray:
    """Boolean mask of the samples that lie inside the given laps."""
    mask = np.zeros(n, dtype=bool)
    for lap in laps:
        if not (0 <= lap.i_start <= lap.i_end <= n):
            raise LapsError(f"lap {lap.lap} sample range [{lap.i_start}, {lap.i_end}) is outside the telemetry")
        mask[lap.i_start : lap.i_end] = True
    return mask


def lap_table(samples: Mapping[str, Any], laps: Sequence[Lap]) -> list[dict[str, Any]]:
    """One row per lap: lap time and the per-sample metrics over the lap's samples."""
    cols = _columns(samples, METRIC_COLUMNS)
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
    cols = _columns(samples, METRIC_COLUMNS)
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
    cols = _columns(samples, ("a_y", "ltr"))
    a_y, ltr = np.abs(cols["a_y"]), np.abs(cols["ltr"])
    if laps is None:
        return a_y, ltr
    mask = in_laps(len(a_y), laps)
    return a_y[mask], ltr[mask]


def _occupied(ay: np.ndarray, ltr: np.ndarray, bin_width: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(bin index, samples, sum of |LTR|) of each bin of width `bin_width` that holds a sample,
    ascending; indices past 2^62 (|a_y| beyond any physics) share the last one."""
    with np.errstate(over="ignore"):  # 1e308 / 0.2 is inf, then the last index: as meant
        k = np.floor(np.minimum(ay / bin_width, 2.0 ** 62)).astype(np.int64)  # finite: _columns checked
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


def delta_pct(a: float | None, b: float | None) -> float | None:
    """100 (a - b) / b as in the paper's Delta % column; None when undefined."""
    if a is None or b is None or b == 0:
        return None
    return 100.0 * (a - b) / b


def _run_samples(run: Any, name: str) -> tuple[dict[str, np.ndarray], float, dict[str, Any]]:
    """Validated (samples as arrays, track length, meta) of a run dict from `rollrace run -o`."""
    if not isinstance(run, Mapping):
        raise LapsError(f"run {name} must be a JSON object, got {type(run).__name__}")
    meta = run.get("meta", {})
    if not isinstance(meta, Mapping):
        raise LapsError(f"run {name}: 'meta' must be an object")
    length = meta.get("track_length_m")
    if isinstance(length, bool) or not isinstance(length, (int, float)) or not math.isfinite(length) or length <= 0:
        raise LapsError(f"run {name}: meta.track_length_m must be a positive number, got {length!r}")
    raw = run.get("samples")
    if raw is None:
        raise LapsError(f"run {name} has no 'samples'")
    if not isinstance(raw, Mapping) or not raw:
        raise LapsError(f"run {name}: 'samples' must be a non-empty object of columns")
    samples: dict[str, np.ndarray] = {}
    n: int | None = None
    for column, values in raw.items():
        x = np.asarray(values)
        # Only numbers (ints, floats, booleans): strings or nulls give a non-numeric dtype.
        if x.ndim != 1 or x.dtype.kind not in "biuf":
            raise LapsError(f"run {name}: samples column '{column}' must be a list of numbers")
        if n is not None and len(x) != n:
            raise LapsError(f"run {name}: samples columns have unequal lengths ('{column}' has {len(x)}, expected {n})")
        n = len(x)
        samples[column] = x.astype(float)
    try:
        _columns(samples, ("t", "progress_m") + METRIC_COLUMNS)
    except LapsError as exc:
        raise LapsError(f"run {name}: {exc}") from None
    return samples, float(length), dict(meta)


def _out_laps(meta: Mapping[str, Any], name: str) -> int:
    """The untimed laps a run file says it started with (meta.out_laps; 0 for older files)."""
    n = meta.get("out_laps", 0)
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise LapsError(f"run {name}: meta.out_laps must be a non-negative integer, got {n!r}")
    return n


def timed_run(run: Any, name: str) -> tuple[dict[str, np.ndarray], list[Lap], float, dict[str, Any]]:
    """(samples, timed laps, track length, meta) of a run dict from `rollrace run -o`, its laps
    recomputed from the samples (the out-laps its meta names left out)."""
    samples, length, meta = _run_samples(run, name)
    return samples, segment_laps(samples["t"], samples["progress_m"], length, _out_laps(meta, name)), length, meta


def _run_label(meta: Mapping[str, Any]) -> str:
    """A short name for the run: meta 'label' if given, else roll mode and plant."""
    if isinstance(meta.get("label"), str) and meta["label"]:
        return meta["label"]
    parts = []
    roll = meta.get("roll")
    if isinstance(roll, bool):
        parts.append("roll ON" if roll else "roll OFF")
    elif isinstance(roll, str) and roll:
        parts.append(f"roll {roll.upper()}")
    if isinstance(meta.get("plant"), str) and meta["plant"]:
        parts.append(meta["plant"])
    return ", ".join(parts) or "run"


def compare(run_a: Mapping[str, Any], run_b: Mapping[str, Any], lap_params: LapParams = LapParams()) -> dict[str, Any]:
    """Candidate run a (roll ON) against baseline run b (roll OFF), recomputed from samples.

    Laps and metrics are recomputed from each run's telemetry (not its stored summary), so a
    summary written by an older version cannot disagree with the comparison.
    (LapParams is frozen, so the default instance is safe to share.)
    """
    samples_a, laps_a, length_a, meta_a = timed_run(run_a, "A")
    samples_b, laps_b, length_b, meta_b = timed_run(run_b, "B")
    summary_a = summarize(samples_a, laps_a)
    summary_b = summarize(samples_b, laps_b)
    metrics = {
        key: {"a": summary_a[key], "b": summary_b[key], "delta_pct": delta_pct(summary_a[key], summary_b[key])}
        for key in METRIC_KEYS
    }
    # Only completed laps' samples: the same samples the metrics use (all when none completed).
    bins = ltr_bins(
        samples_a,
        samples_b,
        lap_params.ltr_bin_width,
        lap_params.ltr_bin_min_samples,
        laps_a or None,
        laps_b or None,
    )
    reductions = [b["reduction_pct"] for b in bins if b["reduction_pct"] is not None]

    def side(meta: dict[str, Any], summary: dict[str, Any], length: float) -> dict[str, Any]:
        return {
            "label": _run_label(meta),
            "plant": meta.get("plant"),
            "roll": meta.get("roll"),
            "track_length_m": length,
            "completed_laps": summary["completed_laps"],
        }

    return {
        "metrics": metrics,
        "ltr_bins": bins,
        "ltr_reduction_max_pct": max(reductions) if reductions else None,
        "ltr_bin_width": lap_params.ltr_bin_width,
        "ltr_bin_min_samples": lap_params.ltr_bin_min_samples,
        "a": side(meta_a, summary_a, length_a),
        "b": side(meta_b, summary_b, length_b),
    }


def _fmt(x: float | None, digits: int) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def _fmt_pct(x: float | None) -> str:
    return "-" if x is None else f"{x:+.1f}%"


# Decimal places per metric, as the paper prints them (LTR rows: three, like a_y).
_DIGITS = {"mean_lap_time_s": 2, "fastest_lap_s": 2, "slowest_lap_s": 2, "mean_speed_mps": 2, "peak_speed_mps": 2}


def format_compare(result: Mapping[str, Any]) -> str:
    """Plain-text tables in the paper's layout: Metric | B (baseline) | A (candidate) | Delta %."""
    a = result.get("a", {}).get("label", "A")
    b = result.get("b", {}).get("label", "B")
    head_b, head_a = f"B: {b}", f"A: {a}"
    rows = [
        (METRIC_LABELS.get(key, key), _fmt(m["b"], _DIGITS.get(key, 3)), _fmt(m["a"], _DIGITS.get(key, 3)), _fmt_pct(m["delta_pct"]))
        for key, m in result["metrics"].items()
    ]
    if "completed_laps" in result.get("a", {}) and "completed_laps" in result.get("b", {}):
        rows.append(("Completed laps", str(result["b"]["completed_laps"]), str(result["a"]["completed_laps"]), ""))
    widths = [max(len(r[i]) for r in rows + [("Metric", head_b, head_a, "Delta %")]) for i in range(4)]

    def line(cells: Sequence[str]) -> str:
        return "  ".join([cells[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]).rstrip()

    out = [line(("Metric", head_b, head_a, "Delta %")), line(["-" * w for w in widths])]
    out += [line(r) for r in rows]

    out += ["", "Mean |LTR| at matched |a_y| (A vs B)"]
    bins = result.get("ltr_bins", [])
    if bins:
        bhead = ("|a_y| [m/s^2]", "n_a", "n_b", "LTR a", "LTR b", "reduction")
        brows = [
            (
                f"{x['ay_lo']:.2f}-{x['ay_hi']:.2f}",
                str(x["n_a"]),
                str(x["n_b"]),
                f"{x['ltr_a']:.3f}",
                f"{x['ltr_b']:.3f}",
                "-" if x["reduction_pct"] is None else f"{x['reduction_pct']:.1f}%",
            )
            for x in bins
        ]
        bw = [max(len(r[i]) for r in brows + [bhead]) for i in range(len(bhead))]
        out.append("  ".join(c.rjust(w) for c, w in zip(bhead, bw)))
        out.append("  ".join("-" * w for w in bw))
        out += ["  ".join(c.rjust(w) for c, w in zip(r, bw)) for r in brows]
    else:
        out.append("(no |a_y| bin has enough samples in both runs)")
    best = result.get("ltr_reduction_max_pct")
    out.append(f"Max mean |LTR| reduction: {'-' if best is None else f'{best:.1f}%'}")
    return "\n".join(out)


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
