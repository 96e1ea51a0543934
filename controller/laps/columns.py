"""Telemetry columns checked before any lap metric reads them, and the one error they raise."""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np


class LapsError(ValueError):
    """Telemetry or a run file that metrics cannot be computed from."""


def column(samples: Mapping[str, Any], name: str, n: int | None = None) -> np.ndarray:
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


def columns(samples: Mapping[str, Any], names: Sequence[str]) -> dict[str, np.ndarray]:
    """The named columns, checked as `column` does and all of the first one's length."""
    if not isinstance(samples, Mapping):
        raise LapsError("telemetry must be a mapping of column name to samples")
    n = len(column(samples, names[0]))
    return {name: column(samples, name, n) for name in names}
