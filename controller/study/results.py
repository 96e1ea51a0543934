"""A study's result table: one row per run, the point's coordinates beside the run's metrics.

Built from stored runs (plain dicts as `server.db` returns them), so a resumed study's table
holds the runs of every session, not only the last one's.
"""

from __future__ import annotations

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
