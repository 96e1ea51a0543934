"""Lap segmentation and the paper's lap metrics (Table 'Baseline vs. active roll control').

Pure functions, NumPy in and out, one job each. A run's telemetry is a dict of equal-length
1-D columns sampled at 50 Hz; these functions need only `t`, `progress_m`, `v`, `a_y`, `ltr`
and `cte`. Every output is JSON-ready: plain floats or None, never NaN.

`columns` checks telemetry columns (`LapsError`), `segment` cuts laps, `metrics` computes the
table, the lap rows and the LTR bins, `run_data` reads a run file, `compare` sets two runs side
by side, `text` prints that, `timing` summarizes the loop's timing series.
"""

from controller.laps.columns import LapsError
from controller.laps.compare import compare, delta_pct
from controller.laps.metrics import (
    LAP_TIME_METRICS,
    METRIC_COLUMNS,
    METRIC_KEYS,
    METRIC_LABELS,
    SAMPLE_METRICS,
    Row,
    lap_table,
    ltr_bins,
    summarize,
)
from controller.laps.run_data import timed_run
from controller.laps.segment import Lap, in_laps, segment_laps
from controller.laps.text import format_compare
from controller.laps.timing import solve_time_stats, timing_stats

__all__ = [
    "LAP_TIME_METRICS",
    "METRIC_COLUMNS",
    "METRIC_KEYS",
    "METRIC_LABELS",
    "SAMPLE_METRICS",
    "Lap",
    "LapsError",
    "Row",
    "compare",
    "delta_pct",
    "format_compare",
    "in_laps",
    "lap_table",
    "ltr_bins",
    "segment_laps",
    "solve_time_stats",
    "summarize",
    "timed_run",
    "timing_stats",
]
