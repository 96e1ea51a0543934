"""A run file's samples (`rollrace run -o`) read and checked, its timed laps recomputed."""

from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

from controller.laps.columns import LapsError, columns
from controller.laps.metrics import METRIC_COLUMNS
from controller.laps.segment import Lap, segment_laps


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
        columns(samples, ("t", "progress_m") + METRIC_COLUMNS)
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
