"""Raceline files: JSON (ours, loaded back with validation) and TUMFTM-style CSV.

JSON: {"s", "x", "y", "psi", "v", "kappa", "t": [...], "length_m", "lap_time_s", "track",
"params"} plus, when known, "n", "a_x", "beta", "psi_dot", "m_psi", "s_center" (arrays of the
same length) and "solve_time_s", "status", "iterations". A file with only the required keys
loads too: psi_dot = v kappa, beta = 0, a_x from dv/dt, n = NaN (unknown without the track).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from controller.raceline.line import Raceline, RacelineError

FORMAT = "rollrace-raceline"
VERSION = 1
REQUIRED_ARRAYS = ("s", "x", "y", "psi", "v", "kappa", "t")
OPTIONAL_ARRAYS = ("n", "a_x", "beta", "psi_dot")
REQUIRED_KEYS = REQUIRED_ARRAYS + ("length_m", "lap_time_s", "track", "params")
CSV_COLUMNS = "# s_m; x_m; y_m; psi_rad; kappa_radpm; vx_mps; ax_mps2"


def raceline_to_dict(rl) -> dict[str, Any]:
    out: dict[str, Any] = {"format": FORMAT, "version": VERSION}
    for name in rl.ARRAYS:
        a = np.asarray(getattr(rl, name), dtype=float)
        if np.all(np.isfinite(a)):  # a derived-unknown n (NaN) is left out
            out[name] = a.tolist()
    for name, a in rl.extra.items():
        a = np.asarray(a, dtype=float)
        if np.all(np.isfinite(a)):
            out[name] = a.tolist()
    out.update(length_m=rl.length_m, lap_time_s=rl.lap_time_s, track=rl.track, params=rl.params,
               solve_time_s=rl.solve_time_s, status=rl.status, iterations=rl.iterations)
    return out


def _number(data: dict, key: str, where: str) -> float:
    v = data[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
        raise _error(f"{where}: '{key}' must be a positive number, got {v!r}")
    return float(v)


def _error(message: str):
    return RacelineError(message)


def _array(value: Any) -> np.ndarray | None:
    """The list as a float array, or None if it is not a list of finite numbers."""
    if not isinstance(value, list):
        return None
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return None
    a = np.asarray(value, dtype=float)
    return a if np.all(np.isfinite(a)) else None


def raceline_from_dict(data: Any, where: str = "raceline"):
    """A validated `Raceline` from a JSON-like dict; RacelineError names the first problem."""
    if not isinstance(data, dict):
        raise _error(f"{where}: expected a JSON object, got {type(data).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in data]
    if missing:
        raise _error(f"{where}: missing key(s) {', '.join(repr(k) for k in missing)}")
    arrays: dict[str, np.ndarray] = {}
    for key in REQUIRED_ARRAYS + tuple(k for k in OPTIONAL_ARRAYS if k in data):
        a = _array(data[key])
        if a is None:
            raise _error(f"{where}: '{key}' must be a list of finite numbers")
        arrays[key] = a
    m = len(arrays["s"])
    for key, a in arrays.items():
        if len(a) != m:
            raise _error(f"{where}: arrays have unequal lengths ('s' has {m}, '{key}' has {len(a)})")
    if m < 3:
        raise _error(f"{where}: at least 3 points needed, got {m}")
    length, lap = _number(data, "length_m", where), _number(data, "lap_time_s", where)
    if not isinstance(data["track"], str):
        raise _error(f"{where}: 'track' must be a string")
    if not isinstance(data["params"], dict):
        raise _error(f"{where}: 'params' must be an object")
    s, t, v = arrays["s"], arrays["t"], arrays["v"]
    if abs(s[0]) > 1e-9 or np.any(np.diff(s) <= 0) or s[-1] >= length:
        raise _error(f"{where}: 's' must increase strictly from 0 and stay below length_m = {length}")
    if abs(t[0]) > 1e-9 or np.any(np.diff(t) <= 0) or t[-1] >= lap:
        raise _error(f"{where}: 't' must increase strictly from 0 and stay below lap_time_s = {lap}")
    if np.any(v <= 0):
        raise _error(f"{where}: 'v' must be positive")
    # Defaults for files that carry only the required keys (see the module docstring).
    arrays.setdefault("psi_dot", v * arrays["kappa"])
    arrays.setdefault("beta", np.zeros(m))
    arrays.setdefault("n", np.full(m, np.nan))
    if "a_x" not in arrays:
        arrays["a_x"] = (np.roll(v, -1) - v) / np.diff(np.append(t, lap))
    extra = {}
    for key, value in data.items():
        if key not in REQUIRED_KEYS + OPTIONAL_ARRAYS and isinstance(value, list):
            a = _array(value)
            if a is not None and len(a) == m:
                extra[key] = a
    status = data.get("status", "unknown")
    solve = data.get("solve_time_s", 0.0)
    iters = data.get("iterations", 0)
    return Raceline(
        **{k: arrays[k] for k in Raceline.ARRAYS}, length_m=length, lap_time_s=lap,
        track=data["track"], params=data["params"],
        solve_time_s=float(solve) if isinstance(solve, (int, float)) else 0.0,
        status=str(status), iterations=int(iters) if isinstance(iters, int) else 0, extra=extra,
    )


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def save_raceline_json(rl, path: str | Path) -> None:
    _write_atomic(Path(path), json.dumps(raceline_to_dict(rl), allow_nan=False))


def load_raceline_json(path: str | Path):
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise _error(f"raceline file not found: {path}") from None
    except json.JSONDecodeError as exc:
        raise _error(f"raceline file {path} is not valid JSON: {exc.msg} (line {exc.lineno})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise _error(f"cannot read raceline file {path}: {exc}") from None
    return raceline_from_dict(data, where=f"raceline file {path}")


def save_raceline_csv(rl, path: str | Path) -> None:
    """TUMFTM-style raceline CSV (';'-separated, '#' header lines)."""
    header = [
        f"# rollrace raceline of track '{rl.track}': lap time {rl.lap_time_s:.4f} s, "
        f"length {rl.length_m:.4f} m, {len(rl.s)} points, closed (the first point follows the last)",
        "# s_m, psi_rad and kappa_radpm are of the raceline path itself, not of the centerline;",
        "# psi_rad is the path tangent's heading (the robot's yaw plus sideslip beta), vx_mps the speed,",
        "# ax_mps2 the longitudinal acceleration from this point to the next.",
        "# Heading convention (ours): psi measured from +x, counter-clockwise, unwrapped.",
        "# TUMFTM's own files use north = 0: convert with psi_tum = psi - pi/2, wrapped to [-pi, pi).",
        CSV_COLUMNS,
    ]
    cols = np.column_stack([rl.s, rl.x, rl.y, rl.chi, rl.kappa, rl.v, rl.a_x])
    lines = ["; ".join(f"{v:.7f}" for v in row) for row in cols]
    _write_atomic(Path(path), "\n".join(header + lines) + "\n")
