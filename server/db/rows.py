"""Rows in and out of the store: input checks with one-line messages (ServiceError) and the
ORM rows as the JSON-ready dicts the store returns. No sessions here.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any

import numpy as np

from server.errors import InvalidInput
from controller.telemetry import ISSUED_COLUMNS, SAMPLE_COLUMNS, WHEEL_COLUMNS
from server.db.models import LAP_METRICS, Lap, Raceline, Run, Track

LAP_KEYS: tuple[str, ...] = ("lap", "time_s", *LAP_METRICS)
# The issued command is a run file's column the store accepts and does not keep (the table has
# the command as the low level got it).
SAMPLE_INPUT = frozenset(SAMPLE_COLUMNS) | frozenset(WHEEL_COLUMNS) | frozenset(ISSUED_COLUMNS)


def one_line(exc: BaseException, limit: int = 300) -> str:
    inner = getattr(exc, "orig", None) or exc
    lines = str(inner).strip().splitlines() or [type(inner).__name__]
    line = lines[0].strip()
    return line if len(line) <= limit else line[: limit - 3] + "..."


def iso(dt: datetime | None) -> str | None:
    return None if dt is None else dt.isoformat()


def finite(value: Any, what: str, *, optional: bool = False) -> float | None:
    if value is None and optional:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            value = float(value)  # numpy scalars
        except (TypeError, ValueError):
            raise InvalidInput(f"{what} must be a number, got {value!r}") from None
    value = float(value)
    if not math.isfinite(value):
        raise InvalidInput(f"{what} must be finite, got {value!r}")
    return value


# A NUL in the JSON text: \u0000 after an even number of backslashes (an odd number would
# make it an escaped backslash followed by the letters u0000).
_JSON_NUL = re.compile(r"(?<!\\)(?:\\\\)*\\u0000")


def no_nul(text: str, what: str) -> str:
    """`text` unless it holds a NUL character, which PostgreSQL cannot store (in text or JSON)
    and SQLite would: refused on both, so a row is accepted by both or by neither."""
    if "\x00" in text:
        raise InvalidInput(f"{what} contains a NUL character (\\u0000), which cannot be stored")
    return text


def require_dict(data: Any, what: str) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise InvalidInput(f"{what} must be a JSON object, got {type(data).__name__}")
    try:  # checked here, so both backends refuse the same things (NaN, numpy arrays, NUL, ...)
        text = json.dumps(data, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"{what} is not JSON: {one_line(exc)}") from None
    if "\\u0000" in text and _JSON_NUL.search(text):
        raise InvalidInput(f"{what} contains a NUL character (\\u0000) in a string, which cannot be stored")
    return dict(data)


def require_text(value: Any, what: str) -> str:
    """A stored free text (run notes): a string (None: empty) without NUL."""
    if value is None:
        return ""
    if not isinstance(value, str):
        raise InvalidInput(f"{what} must be a string, got {type(value).__name__}")
    return no_nul(value, what)


def require_name(name: Any) -> str:
    if not isinstance(name, str) or not name.strip():
        raise InvalidInput("track name must be a non-empty string")
    name = no_nul(name.strip(), "track name")
    if len(name) > 200:
        raise InvalidInput("track name is longer than 200 characters")
    return name


def track_dict(t: Track) -> dict[str, Any]:
    return {"id": t.id, "name": t.name, "data": t.data, "version": t.version, "parent_id": t.parent_id,
            "created_at": iso(t.created_at), "updated_at": iso(t.updated_at)}


def raceline_dict(r: Raceline) -> dict[str, Any]:
    return {"id": r.id, "track_id": r.track_id, "data": r.data, "lap_time_s": r.lap_time_s,
            "created_at": iso(r.created_at)}


def run_dict(r: Run, track_name: str | None, laps_completed: int) -> dict[str, Any]:
    return {
        "id": r.id, "track_id": r.track_id, "track_name": track_name, "plant": r.plant, "roll": r.roll,
        "laps_requested": r.laps_requested, "laps_completed": int(laps_completed or 0), "v_max": r.v_max,
        "seed": r.seed, "params": r.params, "code_version": r.code_version, "realtime": r.realtime,
        "status": r.status, "error": r.error, "notes": r.notes, "owner": r.owner,
        "created_at": iso(r.created_at), "started_at": iso(r.started_at),
        "finished_at": iso(r.finished_at), "summary": r.summary, "study_id": r.study_id,
        "study_point": r.study_point,
    }  # fmt: skip


def lap_dict(lap: Lap) -> dict[str, Any]:
    return {"run_id": lap.run_id, **{k: getattr(lap, k) for k in LAP_KEYS}, "created_at": iso(lap.created_at)}


def lap_values(lap: Mapping[str, Any]) -> dict[str, Any]:
    if not isinstance(lap, Mapping):
        raise InvalidInput(f"lap must be a mapping, got {type(lap).__name__}")
    unknown = sorted(set(lap) - set(LAP_KEYS))
    if unknown:
        raise InvalidInput(f"unknown lap field(s): {', '.join(map(str, unknown))}")
    number = lap.get("lap")
    if isinstance(number, bool) or not isinstance(number, int) or number < 0:
        raise InvalidInput(f"lap number must be a non-negative integer, got {number!r}")
    values: dict[str, Any] = {"lap": int(number), "time_s": finite(lap.get("time_s"), "lap time_s")}
    for key in LAP_METRICS:
        values[key] = finite(lap.get(key), f"lap {key}", optional=True)
    return values


def _all_finite(values: list) -> list[float] | None:
    """The column as floats when every value is a finite number, in one NumPy pass; None
    otherwise (a None, a NaN, text...), for the per-value checks and their messages. A lap is
    ~400 x 30 values, and the per-value loop was a quarter of add_lap's time, under the GIL the
    API's reads wait on."""
    if not values or type(values[0]) is not float:
        return None
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.ndim != 1 or not np.isfinite(arr).all():
        return None
    return arr.tolist()


def sample_columns(samples: Mapping[str, Sequence[Any]]) -> tuple[dict[str, list[float | None]], int]:
    """Validated telemetry columns (every input column, wheel loads NULL where absent) and n.

    Checks: known columns, the required ones present, equal lengths, numbers finite. None in
    a required column is left to the database's NOT NULL constraint (the whole transaction
    then rolls back).
    """
    if not isinstance(samples, Mapping):
        raise InvalidInput(f"samples must be a mapping of column to values, got {type(samples).__name__}")
    unknown = sorted(set(samples) - SAMPLE_INPUT)
    if unknown:
        raise InvalidInput(f"unknown sample column(s): {', '.join(map(str, unknown))}")
    missing = [c for c in SAMPLE_COLUMNS if c not in samples]
    if missing:
        raise InvalidInput(f"samples lack column(s): {', '.join(missing)}")
    columns: dict[str, list[float | None]] = {}
    n: int | None = None
    for name in (*SAMPLE_COLUMNS, *WHEEL_COLUMNS):
        if name not in samples:
            continue
        values = list(samples[name])
        if n is None:
            n = len(values)
        elif len(values) != n:
            raise InvalidInput(f"sample column '{name}' has {len(values)} values, expected {n}")
        fast = _all_finite(values)
        if fast is not None:
            columns[name] = fast
            continue
        out: list[float | None] = []
        for v in values:
            if v is None:
                out.append(None)
            elif type(v) is float:
                if not math.isfinite(v):
                    raise InvalidInput(f"sample column '{name}' has a non-finite value ({v!r})")
                out.append(v)
            else:
                out.append(finite(v, f"sample column '{name}'"))
        columns[name] = out
    n = n or 0
    for name in WHEEL_COLUMNS:
        if name not in columns:
            columns[name] = [None] * n
    return columns, n
