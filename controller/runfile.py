"""Run files (`rollrace run -o run.json`): what one run did, enough to compare it later.

{"meta": {...}, "laps": [...], "summary": {...}, "samples": {column: [...]}, "events": [...]}
meta records the track, plant, roll, seed, the exact parameters used and the code version.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from controller.loop import RunResult
from controller.params import Params, to_dict


def code_version() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=5)
        if out.returncode == 0 and out.stdout.strip():
            return out.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return metadata.version("rollrace")
    except metadata.PackageNotFoundError:
        return "unknown"


def _clean(x: Any) -> Any:
    """JSON-safe: NaN/inf become null (JSON has no NaN), numpy scalars become floats."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def run_document(result: RunResult, *, track, raceline, plant: str, roll: bool, seed: int, params: Params,
                 clock: str, roll_model: str | None = None) -> dict:
    meta = {
        "label": f"roll {'ON' if roll else 'OFF'} ({plant})",
        "track": track.name,
        "track_length_m": track.length_m,
        "plant": plant,
        "roll": roll,
        "roll_model": roll_model,
        "seed": seed,
        "clock": clock,
        "vmax": params.mpc.bounds.v_max,
        "raceline_lap_time_s": raceline.lap_time_s,
        "params": to_dict(params),
        "code_version": code_version(),
        "created_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "status": result.status,
    }
    return _clean({
        "meta": meta,
        "laps": result.lap_rows(),
        "summary": result.summary,
        "samples": {k: v for k, v in result.samples.items()},
        "events": result.events,
    })


def write_run(doc: dict, path: str | Path) -> None:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(doc, allow_nan=False))
    tmp.replace(p)  # never leave a half-written run file behind
