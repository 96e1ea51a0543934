"""Run files (`rollrace run -o run.json`): what one run did, enough to compare it later.

{"meta": {...}, "laps": [...], "summary": {...}, "samples": {column: [...]}, "events": [...]}
meta records the track, plant, roll, seed, the exact parameters used and the code version.
"""

from __future__ import annotations

import datetime as _dt
import json
import subprocess
from importlib import metadata
from pathlib import Path

from controller.jsonsafe import clean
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
        "v_max": params.mpc.bounds.v_max,
        "start": result.summary.get("start", params.laps.start),
        "out_laps": int(result.summary.get("out_laps", params.laps.out_laps)),
        "raceline_lap_time_s": raceline.lap_time_s,
        "params": to_dict(params),
        "code_version": code_version(),
        "created_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "status": result.status,
    }
    return clean({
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
