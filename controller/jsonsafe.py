"""JSON-safe copies of results: the one cleaner for run files, the store and live telemetry."""

from __future__ import annotations

import math
from typing import Any


def clean(x: Any) -> Any:
    """JSON-safe: NaN/inf -> None (JSON has no NaN), numpy scalars and arrays -> Python numbers
    and lists, tuples -> lists, keys -> strings (what JSON would make of them anyway)."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if hasattr(x, "tolist"):  # numpy array or scalar
        return clean(x.tolist())
    if isinstance(x, float):
        return float(x) if math.isfinite(x) else None
    return x
