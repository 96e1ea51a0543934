"""A study's result table: one row per run, the point's coordinates beside the run's metrics.

Built from stored runs (plain dicts as `server.db` returns them), so a resumed study's table
holds the runs of every session, not only the last one's.
"""

from __future__ import annotations

import json
import re
from typing import Any

from controller.study.points import axis_value

# From the run's summary (controller.laps.summarize and the loop's counters).
METRICS: tuple[str, ...] = (
    "completed_laps", "mean_lap_time_s", "fastest_lap_s", "mean_speed_mps", "peak_speed_mps",
    "mean_lateral_accel_mps2", "peak_lateral_accel_mps2", "mean_abs_ltr", "peak_abs_ltr",
    "mean_abs_cte_m", "peak_abs_cte_m", "lift_offs", "rollovers", "off_tracks", "sim_time_s", "wall_time_s",
)


def result_row(run: dict[str, Any], axes: list[str]) -> dict[str, Any]:
    summary = run.get("summary") or {}
    row: dict[str, Any] = {"run_id": run["id"], "point": run.get("study_point"), "plant": run["plant"],
                           "roll": bool(run["roll"]), "seed": run.get("seed")}
    for path in axes:
        row[path] = axis_value(run.get("params") or {}, path)
    row["status"] = run["status"]
    row["error"] = run.get("error")
    for name in METRICS:
        v = summary.get(name)
        row[name] = float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
    return row


def result_rows(runs: list[dict[str, Any]], axes: list[str]) -> list[dict[str, Any]]:
    return [result_row(r, axes) for r in sorted(runs, key=lambda r: r["id"])]


def parquet_name(study_id: int, name: str) -> str:
    """The study's Parquet file name: its id first, so two names with one slug (`..` and a
    name in another script both give "study") never share a file."""
    slug = re.sub(r"[^A-Za-z0-9]+", "-", name).strip("-").lower()[:80] or "study"
    return f"study-{study_id}-{slug}.parquet"


def results_parquet(runs: list[dict[str, Any]], axes: list[str], study_id: int, name: str) -> tuple[bytes, int]:
    """The study's runs as one Parquet file, one row per run: (its bytes, rows). The study's id
    and name go in the file's metadata (`rollrace.study`)."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = result_rows(runs, axes)
    table = pa.Table.from_pylist(rows) if rows else pa.table({"run_id": pa.array([], pa.int64())})
    meta = {b"rollrace.study": json.dumps({"id": study_id, "name": name}).encode()}
    buf = io.BytesIO()
    pq.write_table(table.replace_schema_metadata(meta), buf)
    return buf.getvalue(), len(rows)
