"""How a run ended, for the store: the run status of each loop end and the error text it keeps."""

from __future__ import annotations

# controller.loop's end states -> server.db.models.RUN_STATUSES.
RESULT_STATUS = {"completed": "completed", "stopped": "stopped", "rollover": "aborted", "timeout": "aborted",
                 "link_lost": "aborted", "failed": "failed"}


def run_error(result, laps_requested: int, stop_reason: str) -> str | None:
    """The error text a run keeps for how `run_laps` ended (None for a completed run)."""
    status = result.status

    def event(kind: str) -> dict | None:
        return next((e for e in result.events if e["kind"] == kind), None)

    if status == "completed":
        return None
    if status == "rollover":
        ev = event("rollover")
        return "rollover" + (f" at t = {ev['t']:.2f} s: {ev['detail']}" if ev else "")
    if status == "timeout":
        return (f"timeout: {len(result.laps)} of {laps_requested} laps in "
                f"{result.summary.get('sim_time_s', 0.0):.1f} s of simulated time")
    if status == "stopped":
        return stop_reason
    if status == "link_lost":
        ev = event("link_lost")
        return ev["detail"] if ev else "robot link lost"
    if status == "failed":
        ev = event("solver_crashed")
        return ev["detail"] if ev else "the controller loop failed"
    return f"unexpected loop status {status!r}"
