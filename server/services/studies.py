"""A study point's run, recorded as the run manager records a server run.

The run's end maps to a run status and its error text by the run manager's own rules
(`run_end`), and its summary gets what the manager adds (raceline lap time, track length,
events); the whole run is then written in one transaction (`StudyStore.add_point_run`).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

from controller.jsonsafe import clean
from controller.study import Point, PointRun, drive_point
from server.db.studies import StudyStore
from server.services.run_end import RESULT_STATUS, run_error


def outcome(run: PointRun, laps: int) -> tuple[str, str | None, dict[str, Any] | None]:
    """(run status, error text, summary) of a driven point."""
    msg = run.result
    if msg.get("type") != "result":
        return "failed", msg.get("error") or "the run did not report a result", None
    result = SimpleNamespace(status=msg["status"], events=msg.get("events", []), laps=[None] * int(msg.get("n_laps", 0)),
                             summary=msg.get("summary", {}))
    status = RESULT_STATUS.get(result.status, "failed")
    summary = dict(result.summary)
    summary.update(raceline_lap_time_s=run.raceline_lap_time_s, track_length_m=run.track_length_m,
                   events=result.events, n_events=msg.get("n_events", len(result.events)))
    return status, run_error(result, laps, "stopped"), clean(summary)


def record_point(studies: StudyStore, study_id: int, track_id: int, point: Point, laps: int, run: PointRun,
                 code_version: str, where: dict[str, Any] | None = None) -> tuple[dict[str, Any], bool]:
    """Store the point's run: (the run, True when this call wrote it; False: it was there)."""
    status, error, summary = outcome(run, laps)
    summary = {**(summary or {}), "study": {"point": point.key, "coords": point.coords, "run_wall_s": run.wall_s,
                                            **(where or {})}}
    return studies.add_point_run(study_id, point.key, track_id=track_id, plant=point.plant, roll=point.roll,
                                 laps=laps, v_max=point.v_max, seed=point.seed, params=point.params,
                                 code_version=code_version, status=status, error=error, summary=clean(summary),
                                 lap_rows=run.laps, tail=run.tail)


@dataclass(frozen=True)
class PointTask:
    """One point to run, as plain picklable data: what a worker (a Ray task, a pool process)
    needs, the database URL included (workers write their runs themselves)."""

    database_url: str
    study_id: int
    track_id: int
    track_name: str
    track_data: dict[str, Any]
    laps: int
    point: Point
    raceline_dir: str
    code_version: str


def check_stop(stop) -> None:
    """KeyboardInterrupt once `stop` (anything with is_set(), or None) is set: the study ends
    as on Ctrl-C, its stored runs kept. A SIGINT that lands inside a CasADi solve comes back as
    that solve's error and the run goes on; the flag it set ends the study here."""
    if stop is not None and stop.is_set():
        raise KeyboardInterrupt("the study was asked to stop")


def execute_point(task: PointTask, where: dict[str, Any] | None = None, stop=None) -> dict[str, Any]:
    """Drive the point and store its run, unless its run is already stored (a retry after the
    write landed, or a point a previous session finished): then nothing is driven again.
    `stop` (a threading.Event) set while it drives: the run ends at its next tick and nothing is
    stored (KeyboardInterrupt): the point is run again in full when the study resumes."""
    from server.db.store import Store

    store = Store(task.database_url, migrate=False)
    try:
        studies = StudyStore(store)
        there = studies.run_of_point(task.study_id, task.point.key)
        if there is not None:
            return {"point": task.point.key, "run_id": there["id"], "status": there["status"], "inserted": False,
                    "drove": False, "wall_s": 0.0}
        p = task.point
        run = drive_point(task.track_data, task.track_name, p.plant, p.roll, task.laps, p.seed, p.params,
                          task.raceline_dir, stop=stop)
        check_stop(stop)
        stored, inserted = record_point(studies, task.study_id, task.track_id, p, task.laps, run, task.code_version,
                                        where)
        return {"point": p.key, "run_id": stored["id"], "status": stored["status"], "inserted": inserted,
                "drove": True, "wall_s": run.wall_s}
    finally:
        store.close()
