"""Studies in the database: the `studies` table and its runs, one per point, written whole.

A study's run is written in one transaction (the run row in its terminal state, its laps, all
of their samples, the tail): a worker killed mid-write leaves nothing, and a retried or
resumed point whose run already landed finds it (`runs.study_id` + `runs.study_point` is
unique) and writes nothing. So retries, resumes and two drivers on one study never give a
duplicate or a lost row.

The tracks, runs, laps and samples tables are the server's (`Store`); this adds to them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import delete, func, select, update
from sqlalchemy.exc import IntegrityError

from server.db.models import TERMINAL_STATUSES, Lap, Run, Study, Track, utcnow
from server.db.rows import finite, iso, lap_values, require_dict, sample_columns
from server.db.run_reads import run_dicts, run_query
from server.db.run_store import process_owner
from server.db.sample_store import insert_samples
from server.db.store import Store
from server.errors import Conflict, InvalidInput, NotFound, ServiceError

STUDY_STATUSES = ("running", "completed", "incomplete", "stopped")  # stopped: by an e-stop (see reason)


def study_dict(st: Study, runs: int = 0) -> dict[str, Any]:
    return {"id": st.id, "name": st.name, "spec": st.spec, "n_points": st.n_points, "status": st.status,
            "reason": st.reason, "runs": int(runs), "created_at": iso(st.created_at), "updated_at": iso(st.updated_at)}


class StudyStore:
    """Study tables on a `Store`'s engine (share one Store, or make one per worker process)."""

    def __init__(self, store: Store):
        self.store = store

    def ensure_track(self, name: str, data: Mapping[str, Any]) -> dict[str, Any]:
        """The stored track of this name and data: created, reused, or a new version of it
        (a track with runs keeps its geometry: Store.update_track)."""
        row = self.store.get_track_by_name(name)
        if row is None:
            try:
                return self.store.create_track(name, data)
            except Conflict:  # another driver created it meanwhile
                row = self.store.get_track_by_name(name)
        if row["data"] == dict(data):
            return row
        return self.store.update_track(row["id"], name, data)

    def open_study(self, name: str, spec: Mapping[str, Any], n_points: int) -> dict[str, Any]:
        """The study of this name (status running), created on first use. Conflict when one of
        that name exists with another spec: its points would not be these."""
        spec = require_dict(spec, "study spec")
        for attempt in (1, 2):
            try:
                with self.store.transaction() as s:
                    st = s.scalar(select(Study).where(Study.name == name).with_for_update())
                    if st is None:
                        now = utcnow()
                        st = Study(name=name, spec=spec, n_points=int(n_points), status="running",
                                   created_at=now, updated_at=now)
                        s.add(st)
                    elif st.spec != spec:
                        raise Conflict(f"a study named '{name}' exists with another spec (study {st.id}); "
                                       f"give this one another name")
                    else:
                        st.status, st.reason = "running", None
                    s.flush()
                    return study_dict(st, self._count(s, st.id))
            except InvalidInput as exc:  # the unique name, taken by a concurrent driver: read it
                if attempt == 2 or not isinstance(exc.__cause__, IntegrityError):
                    raise
        raise AssertionError("unreachable")

    @staticmethod
    def _count(s, study_id: int) -> int:
        return s.scalar(select(func.count(Run.id)).where(Run.study_id == study_id)) or 0

    def set_status(self, study_id: int, status: str, reason: str | None = None) -> None:
        if status not in STUDY_STATUSES:
            raise InvalidInput(f"unknown study status '{status}' (one of {', '.join(STUDY_STATUSES)})")
        with self.store.transaction() as s:
            if s.execute(update(Study).where(Study.id == study_id).values(status=status, reason=reason,
                                                                          updated_at=utcnow())).rowcount == 0:
                raise NotFound(f"no study {study_id}")

    def delete_study(self, study_id: int) -> bool:
        """Delete a study with its runs (their laps and samples with them); False when absent."""
        with self.store.transaction() as s:
            s.execute(delete(Run).where(Run.study_id == study_id))
            return s.execute(delete(Study).where(Study.id == study_id)).rowcount > 0

    def get_study(self, study_id: int) -> dict[str, Any] | None:
        with self.store.transaction() as s:
            st = s.get(Study, study_id)
            return None if st is None else study_dict(st, self._count(s, study_id))

    def done_points(self, study_id: int) -> set[str]:
        """The keys of the points that have their run."""
        with self.store.transaction() as s:
            return set(s.scalars(select(Run.study_point).where(Run.study_id == study_id)))

    def study_runs(self, study_id: int) -> list[dict[str, Any]]:
        with self.store.transaction() as s:
            return run_dicts(s, s.execute(run_query().where(Run.study_id == study_id).order_by(Run.id)).all())

    def run_of_point(self, study_id: int, point: str) -> dict[str, Any] | None:
        with self.store.transaction() as s:
            rows = s.execute(run_query().where(Run.study_id == study_id, Run.study_point == point)).all()
            return run_dicts(s, rows)[0] if rows else None

    def add_point_run(self, study_id: int, point: str, *, track_id: int, plant: str, roll: bool, laps: int,
                      v_max: float | None, seed: int | None, params: Mapping[str, Any], code_version: str,
                      status: str, error: str | None, summary: Mapping[str, Any] | None,
                      lap_rows: Sequence[tuple[Mapping[str, Any], Mapping[str, Sequence[Any]]]],
                      tail: tuple[int, Mapping[str, Sequence[Any]]] | None = None) -> tuple[dict[str, Any], bool]:
        """Store a finished point's run whole: (the run, True), or (the run that was already
        there, False). One transaction: the run row, every lap with its samples, the tail."""
        if status not in TERMINAL_STATUSES:
            raise InvalidInput(f"a study run is stored finished, got status '{status}'")
        if not isinstance(point, str) or not 0 < len(point) <= 64:
            raise InvalidInput("a study point key is 1 to 64 characters")
        laps_in = [(lap_values(row), *sample_columns(cols)) for row, cols in lap_rows]
        tail_in = None if tail is None else (int(tail[0]), *sample_columns(tail[1]))
        params = require_dict(params, "params")
        summary = None if summary is None else require_dict(summary, "summary")
        existing = self.run_of_point(study_id, point)
        if existing is not None:
            return existing, False
        try:
            with self.store.transaction() as s:
                if s.get(Study, study_id) is None:
                    raise NotFound(f"no study {study_id}")
                if s.get(Track, track_id) is None:
                    raise NotFound(f"no track {track_id}")
                now = utcnow()
                run = Run(track_id=track_id, plant=plant, roll=bool(roll), laps_requested=int(laps),
                          v_max=finite(v_max, "v_max", optional=True), seed=seed, params=params,
                          code_version=str(code_version), realtime=False, status=status, error=error, notes="",
                          owner=process_owner(), created_at=now, started_at=now, finished_at=now, summary=summary,
                          study_id=study_id, study_point=point)
                s.add(run)
                s.flush()  # the unique (study_id, study_point) fires here when the point raced in
                for values, cols, n in laps_in:
                    s.add(Lap(run_id=run.id, **values))
                    s.flush()
                    insert_samples(s, run.id, values["lap"], cols, n)
                if tail_in is not None:
                    insert_samples(s, run.id, tail_in[0], tail_in[1], tail_in[2])
                run_id = run.id
        except ServiceError as exc:
            if isinstance(exc.__cause__, IntegrityError):
                existing = self.run_of_point(study_id, point)
                if existing is not None:
                    return existing, False
            raise
        return self.store.get_run(run_id), True
