"""The repository the services use: tracks, racelines, runs, laps and telemetry, as plain dicts.

Every method opens its own session and transaction and closes it before returning, so one
`Store` can be shared by all threads (the run manager's loops, the API's workers). Results
are JSON-ready dicts (datetimes as ISO 8601 UTC strings). Failures raise `ServiceError`
subclasses with one-line messages: `NotFound` (404), `Conflict` (409), `Unavailable`
(503), `ServiceError` itself for refused input (400/422).

A missing track, raceline or run reads as None (`get_*`), or False (`delete_*`); asking for
the children of a missing run (laps, samples) or writing to it raises NotFound.

Rules the store keeps (the database enforces the same ones):
  * a track with runs cannot be deleted (Conflict) nor its data changed: runs must stay
    reproducible, so new data for it makes a new track (version + 1, parent_id = the old one);
    deleting a track deletes its raceline; changing the data of a track without runs drops
    its raceline, which no longer fits it.
  * text and JSON strings with a NUL character are refused (PostgreSQL cannot store them);
    integers beyond their column (ids, laps: 32 bits; seed: 64 bits) are refused (InvalidInput).
  * tags (`set_run_tags`, `update_run`): at most 20 per run, each 1-40 characters of
    [A-Za-z0-9_.:-]; a run dict lists them sorted (`tags`); `list_runs(tags=...)` finds the runs
    having all of them. Deleting a run deletes its tags, laps and samples.
  * run status: queued -> running -> completed | stopped | aborted | failed (queued may end
    directly); a run in a terminal state never changes again (Conflict).
  * `add_lap` writes the lap row and all of its samples in one transaction: a crash or kill
    loses at most the lap in progress. `add_samples` saves the tail of a run (the lap in
    progress when it ended, e.g. a rollover) without a lap row.
  * `abort_stale_runs` (call it once when the server starts) marks runs left queued/running by
    a dead process as aborted and keeps their laps. It does not run on its own in __init__:
    other processes (the CLI, a second server) may open the same database while runs are live.
    Owners hold a heartbeat (`heartbeat`: `runs.heartbeat_at`, stamped every few seconds by the
    run manager), and a run whose owner beats, or is a live process on this host, is spared.
"""

from __future__ import annotations

import os
import socket
import threading
from datetime import timezone
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from typing import Any

from sqlalchemy import case, delete, event, insert, select, text, update
from sqlalchemy.engine import URL
from sqlalchemy.exc import DBAPIError, IntegrityError, InterfaceError, OperationalError, StatementError
from sqlalchemy.orm import Session, sessionmaker

from server.db.engine import make_engine, mask_url, normalize_url
from server.errors import Conflict, InvalidInput, NotFound, ServiceError, Unavailable
from server.db.migrate import current, upgrade
from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from server.db.models import (
    ACTIVE_STATUSES,
    RUN_STATUSES,
    TERMINAL_STATUSES,
    Lap,
    OutOfRange,
    Run,
    Sample,
    Track,
    utcnow,
)
from server.db import run_reads
from server.db.track_store import TrackStore
from server.db.run_reads import require_tags
from server.db.rows import (
    finite, lap_dict, lap_values, no_nul, one_line, require_dict, require_text, run_dict, sample_columns,
)

STALE_RUN_ERROR = "server stopped during the run"
# Not queued again at the next start, on purpose: a run that starts by itself after a restart
# could set a real robot moving with nobody watching. Its parameters are stored; start it again.
STALE_QUEUED_ERROR = ("server stopped while the run was queued: it never drove, and it is not started again by "
                      "itself after a restart (a robot must not start unattended); start it again")
HEARTBEAT_TIMEOUT_S = 30.0  # an owner's heartbeat older than this: the owner is gone
# What get_samples returns by default, in this order.
SAMPLE_OUTPUT_COLUMNS: tuple[str, ...] = ("lap", *SAMPLE_COLUMNS, *WHEEL_COLUMNS)
_SAMPLE_TABLE = Sample.__table__


def _owner() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # exists, owned by someone else
    except OSError:
        return False
    return True


def _local_pid(owner: str | None) -> int | None:
    """The pid of `owner` ("host:pid") when it is a process on this host, else None."""
    if not owner or ":" not in owner:
        return None
    host, _, pid_text = owner.rpartition(":")
    try:
        pid = int(pid_text)
    except ValueError:
        return None
    return pid if host == socket.gethostname() else None


def _owner_alive(owner: str | None) -> bool:
    """Whether `owner` ("host:pid") is another process that is alive on this host."""
    pid = _local_pid(owner)
    return pid is not None and pid != os.getpid() and _pid_alive(pid)


def _insert_samples(s: Session, run_id: int, lap: int, columns: dict[str, list[float | None]], n: int) -> None:
    """Bulk insert in the session's transaction: COPY on PostgreSQL, executemany elsewhere."""
    if n == 0:
        return
    names = list(columns)
    conn = s.connection()
    if conn.dialect.name == "postgresql" and conn.dialect.driver == "psycopg":
        # COPY: ~1.6x the rate of psycopg's pipelined executemany on 400-row laps.
        table = conn.dialect.identifier_preparer.format_table(_SAMPLE_TABLE)
        cols = ", ".join(conn.dialect.identifier_preparer.quote(c) for c in ("run_id", "lap", *names))
        statement = f"COPY {table} ({cols}) FROM STDIN"
        cursor = conn.connection.driver_connection.cursor()
        try:
            with cursor.copy(statement) as copy:
                for vals in zip(*columns.values()):
                    copy.write_row((run_id, lap, *vals))
        except conn.dialect.loaded_dbapi.Error as exc:  # as SQLAlchemy would wrap it (IntegrityError, ...)
            raise DBAPIError.instance(statement, None, exc, conn.dialect.loaded_dbapi.Error) from exc
        finally:
            cursor.close()
        return
    mark = {"qmark": "?", "format": "%s", "pyformat": "%s"}.get(conn.dialect.paramstyle)
    if mark is None:
        s.execute(insert(_SAMPLE_TABLE), [dict(zip(names, vals), run_id=run_id, lap=lap)
                                          for vals in zip(*columns.values())])
        return
    # The driver's executemany on plain tuples: SQLAlchemy's per-row parameter processing was
    # ~40 % of a lap's write (the engine's cursor events, which count writes, still run).
    prep = conn.dialect.identifier_preparer
    cols = ", ".join(prep.quote(c) for c in ("run_id", "lap", *names))
    statement = (f"INSERT INTO {prep.format_table(_SAMPLE_TABLE)} ({cols}) "
                 f"VALUES ({', '.join([mark] * (len(names) + 2))})")
    conn.exec_driver_sql(statement, [(run_id, lap, *vals) for vals in zip(*columns.values())])


class Store(TrackStore):
    """Persistence for the mission-control server (SQLite or PostgreSQL, by URL); the tracks'
    and racelines' methods are TrackStore's (server/db/track_store.py)."""

    def __init__(self, url: str | URL | None = None, *, migrate: bool = True, echo: bool = False):
        if url is None:
            from server.settings import get_settings

            url = get_settings().database_url
        self.url: URL = normalize_url(url)
        self.engine = make_engine(self.url, echo=echo)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        # Bumped by every INSERT, UPDATE or DELETE this engine sends (and by the sample writes,
        # which PostgreSQL's COPY sends past the engine): a read cached at one generation is
        # what the database held then (server.api.read_cache). Writes by another process are
        # not seen here; the cache's age limit bounds those.
        self.generation = 0
        self._uncounted = threading.local()  # set around a write no read shows (heartbeats)
        self._run_generation: dict[int, int] = {}  # per run: its laps' and samples' writes
        event.listen(self.engine, "after_cursor_execute", self._count_write)
        if migrate:
            try:
                upgrade(self.engine)  # a fresh database gets the schema; an old one, new migrations
            except (OperationalError, InterfaceError) as exc:
                self.engine.dispose()
                raise Unavailable(f"database {mask_url(self.url)} unavailable: {one_line(exc)}") from exc

    def run_generation(self, run_id: int) -> int:
        """Bumped after each commit that changes run_id's laps or samples (or deletes it): the
        generation of that run's cached laps and samples, which another run's writes leave alone."""
        return self._run_generation.get(run_id, 0)

    def _run_written(self, run_id: int) -> None:
        self._run_generation[run_id] = self._run_generation.get(run_id, 0) + 1

    def _count_write(self, conn, cursor, statement: str, params, context, executemany) -> None:
        if statement.lstrip()[:6].upper() in ("INSERT", "UPDATE", "DELETE") and not getattr(self._uncounted, "on", False):
            self.generation += 1

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Store({mask_url(self.url)!r})"

    @contextmanager
    def _tx(self) -> Iterator[Session]:
        """One session, one transaction: committed on success, rolled back on any error."""
        g0 = self.generation
        try:
            with self._sessions.begin() as session:
                yield session
            if self.generation != g0:  # it wrote: once more after the commit, so a read cached
                self.generation += 1   # between a write and its commit is never served
        except ServiceError:
            raise
        except (OperationalError, InterfaceError) as exc:
            raise Unavailable(f"database error: {one_line(exc)}") from exc
        except IntegrityError as exc:
            raise InvalidInput(f"rejected by the database: {one_line(exc)}") from exc
        except (DBAPIError, StatementError) as exc:
            if isinstance(getattr(exc, "orig", None), OutOfRange):  # an id or seed beyond its column
                raise InvalidInput(str(exc.orig)) from exc
            raise InvalidInput(f"database error: {one_line(exc)}") from exc

    # ------------------------------------------------------------------ health
    def health(self) -> dict[str, Any]:
        out: dict[str, Any] = {"ok": False, "dialect": self.dialect, "url": mask_url(self.url)}
        try:
            with self.engine.connect() as conn:
                conn.execute(text("SELECT 1"))
            out["schema_revision"] = current(self.engine)
            out["ok"] = True
        except Exception as exc:  # noqa: BLE001 - health reports, never raises
            out["error"] = one_line(exc)
        return out

    # -------------------------------------------------------------------- runs
    def create_run(
        self,
        track_id: int,
        plant: str,
        roll: bool,
        laps: int,
        v_max: float | None,
        seed: int | None,
        params: Mapping[str, Any],
        code_version: str,
        realtime: bool = False,
        notes: str = "",
    ) -> dict[str, Any]:
        """A new run, status `queued`, owned by this process."""
        if not isinstance(plant, str) or not plant:
            raise InvalidInput("plant must be a non-empty string")
        if isinstance(laps, bool) or not isinstance(laps, int) or laps < 0:
            raise InvalidInput(f"laps must be a non-negative integer, got {laps!r}")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
            raise InvalidInput(f"seed must be an integer or None, got {seed!r}")
        no_nul(plant, "plant")
        notes = require_text(notes, "notes")
        run = Run(
            track_id=track_id, plant=plant, roll=bool(roll), laps_requested=laps,
            v_max=finite(v_max, "v_max", optional=True), seed=seed, params=require_dict(params, "params"),
            code_version=str(code_version), realtime=bool(realtime), status="queued", notes=notes or "",
            owner=_owner(),
        )  # fmt: skip
        with self._tx() as s:
            track = s.get(Track, track_id)
            if track is None:
                raise NotFound(f"no track {track_id}")
            s.add(run)
            s.flush()
            return {**run_dict(run, track.name, 0), "tags": []}

    def set_run_status(
        self,
        run_id: int,
        status: str,
        error: str | None = None,
        summary: Mapping[str, Any] | None = None,
    ) -> dict[str, Any]:
        """Move a run to `status` (running sets started_at, a terminal state finished_at)."""
        if status not in RUN_STATUSES:
            raise InvalidInput(f"unknown run status '{status}' (one of {', '.join(RUN_STATUSES)})")
        summary = None if summary is None else require_dict(summary, "summary")
        with self._tx() as s:
            run = s.scalar(select(Run).where(Run.id == run_id).with_for_update())
            if run is None:
                raise NotFound(f"no run {run_id}")
            if run.status in TERMINAL_STATUSES:
                raise Conflict(f"run {run_id} is already {run.status}")
            if status == "queued" and run.status != "queued":
                raise Conflict(f"run {run_id} is {run.status}; it cannot be queued again")
            now = utcnow()
            if status == "running" and run.started_at is None:
                run.started_at = now
            if status in TERMINAL_STATUSES:
                run.finished_at = now
            run.status = status
            if error is not None:
                run.error = str(error)
            if summary is not None:
                run.summary = summary
            s.flush()
            return self._run_in(s, run_id)

    def set_run_notes(self, run_id: int, notes: str) -> dict[str, Any]:
        return self.update_run(run_id, notes=notes)

    def set_run_tags(self, run_id: int, tags: Sequence[str]) -> dict[str, Any]:
        return self.update_run(run_id, tags=tags)

    def update_run(self, run_id: int, notes: str | None = None, tags: Sequence[str] | None = None) -> dict[str, Any]:
        """Set the run's notes and/or replace its tags (None: left as they are), in one
        transaction, whatever the run's status; the run after it. NotFound for no such run."""
        notes = None if notes is None else require_text(notes, "notes")
        tags = None if tags is None else require_tags(tags)
        with self._tx() as s:
            if notes is not None and s.execute(update(Run).where(Run.id == run_id).values(notes=notes)).rowcount == 0:
                raise NotFound(f"no run {run_id}")
            if tags is not None:
                run_reads.set_tags(s, run_id, tags)
            return self._run_in(s, run_id)

    @staticmethod
    def _run_in(s: Session, run_id: int) -> dict[str, Any]:
        run = run_reads.run_in(s, run_id, fresh=True)
        if run is None:
            raise NotFound(f"no run {run_id}")
        return run

    def get_run(self, run_id: int) -> dict[str, Any] | None:
        with self._tx() as s:
            return run_reads.run_in(s, run_id)

    def list_runs(
        self,
        track_id: int | None = None,
        plant: str | None = None,
        roll: bool | None = None,
        status: str | None = None,
        limit: int | None = None,
        offset: int = 0,
        tags: Sequence[str] | None = None,
    ) -> list[dict[str, Any]]:
        """Runs matching every given filter (tags: having all of them), newest first; a page
        of `limit` runs from `offset` when given (None: all)."""
        with self._tx() as s:
            return run_reads.list_runs(s, limit=limit, offset=offset, track_id=track_id, plant=plant, roll=roll,
                                       status=status, tags=tags)

    def count_runs(
        self,
        track_id: int | None = None,
        plant: str | None = None,
        roll: bool | None = None,
        status: str | None = None,
        tags: Sequence[str] | None = None,
    ) -> int:
        """How many runs list_runs would give without a limit."""
        with self._tx() as s:
            return run_reads.count_runs(s, track_id=track_id, plant=plant, roll=roll, status=status, tags=tags)

    def delete_run(self, run_id: int) -> bool:
        """Delete a run with its laps and samples; False when absent; a live run: Conflict."""
        with self._tx() as s:
            status = s.scalar(select(Run.status).where(Run.id == run_id))
            if status is None:
                return False
            if status in ACTIVE_STATUSES:
                raise Conflict(f"run {run_id} is {status}; stop it first")
            s.execute(delete(Run).where(Run.id == run_id))  # laps, samples, tags: ON DELETE CASCADE
        self._run_written(run_id)  # its id may come back (SQLite reuses the highest)
        return True

    def abort_stale_runs(self, *, spare_live_local: bool = True,
                         heartbeat_timeout_s: float | None = HEARTBEAT_TIMEOUT_S) -> int:
        """Mark runs left queued/running by a dead owner as aborted (their laps stay); how many.

        An owner that is another process on this host is alive while that process is (the
        CLI, a second server; one that was killed is dead at once, whatever its heartbeat).
        Any other owner (another host, or this process: a second manager in it) is alive while
        it holds a heartbeat: `heartbeat_at` newer than `heartbeat_timeout_s` (see
        `heartbeat`). Runs of dead owners, or with neither, are stale. spare_live_local False:
        local processes are not asked; heartbeat_timeout_s None: heartbeats are ignored.
        """
        now = utcnow()
        with self._tx() as s:
            active = s.execute(
                select(Run.id, Run.owner, Run.heartbeat_at).where(Run.status.in_(ACTIVE_STATUSES))
            ).all()

            def alive(owner, beat) -> bool:
                pid = _local_pid(owner)
                if pid is not None and pid != os.getpid():
                    return spare_live_local and _pid_alive(pid)
                if heartbeat_timeout_s is None or beat is None:
                    return False
                if beat.tzinfo is None:
                    beat = beat.replace(tzinfo=timezone.utc)
                return (now - beat).total_seconds() < heartbeat_timeout_s

            stale = [rid for rid, owner, beat in active if not alive(owner, beat)]
            if not stale:
                return 0
            result = s.execute(
                update(Run)
                .where(Run.id.in_(stale), Run.status.in_(ACTIVE_STATUSES))
                .values(status="aborted", finished_at=utcnow(),
                        error=case((Run.status == "queued", STALE_QUEUED_ERROR), else_=STALE_RUN_ERROR))
            )
            return result.rowcount

    def heartbeat(self, run_ids: Sequence[int]) -> int:
        """The owner's sign of life: stamp `heartbeat_at` of its runs that are still active."""
        ids = [int(r) for r in run_ids]
        if not ids:
            return 0
        self._uncounted.on = True  # no read shows heartbeat_at: the cached reads stay good
        try:
            with self._tx() as s:
                return s.execute(
                    update(Run).where(Run.id.in_(ids), Run.status.in_(ACTIVE_STATUSES)).values(heartbeat_at=utcnow())
                ).rowcount
        finally:
            self._uncounted.on = False

    # ------------------------------------------------------- laps and samples
    def add_lap(self, run_id: int, lap: Mapping[str, Any], samples: Mapping[str, Sequence[Any]]) -> dict[str, Any]:
        """Commit one completed lap and all of its samples in one transaction (all or nothing).

        `lap`: a controller.laps.lap_table row (lap, time_s, the metrics; a missing metric is
        NULL); `samples`: column -> values, the controller.loop.SAMPLE_COLUMNS, plus the
        WHEEL_COLUMNS where the plant has them. Returns the stored lap.
        """
        values = lap_values(lap)
        columns, n = sample_columns(samples)
        with self._tx() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            row = Lap(run_id=run_id, **values)
            s.add(row)
            try:
                s.flush()
            except IntegrityError as exc:
                raise Conflict(f"run {run_id} already has lap {values['lap']}") from exc
            _insert_samples(s, run_id, values["lap"], columns, n)
            out = lap_dict(row)
        self._run_written(run_id)
        return out

    def add_samples(self, run_id: int, lap: int, samples: Mapping[str, Sequence[Any]]) -> int:
        """Save samples of a lap that did not complete (the tail of a run); returns how many."""
        if isinstance(lap, bool) or not isinstance(lap, int) or lap < 0:
            raise InvalidInput(f"lap number must be a non-negative integer, got {lap!r}")
        columns, n = sample_columns(samples)
        with self._tx() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            if s.scalar(select(Lap.id).where(Lap.run_id == run_id, Lap.lap == lap)) is not None:
                raise Conflict(f"run {run_id} lap {lap} is complete; its samples came with it")
            _insert_samples(s, run_id, lap, columns, n)
        self.generation += 1  # COPY bypasses the engine's events
        self._run_written(run_id)
        return n

    def get_laps(self, run_id: int, out_lap: bool = False) -> list[dict[str, Any]]:
        """The run's timed laps (1, 2, ...); with out_lap, its untimed out-lap (lap 0) first."""
        with self._tx() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            q = select(Lap).where(Lap.run_id == run_id, Lap.lap >= (0 if out_lap else 1)).order_by(Lap.lap)
            return [lap_dict(lap) for lap in s.scalars(q)]

    def get_samples(
        self,
        run_id: int,
        lap: int | None = None,
        columns: Sequence[str] | None = None,
    ) -> dict[str, list]:
        """Telemetry as columns (lists) ordered by lap and t; all laps when `lap` is None."""
        names = list(SAMPLE_OUTPUT_COLUMNS if columns is None else columns)
        unknown = [c for c in names if c not in SAMPLE_OUTPUT_COLUMNS]
        if unknown or not names:
            raise InvalidInput(
                f"unknown sample column(s): {', '.join(map(str, unknown))}" if unknown else "no columns requested"
            )
        table = _SAMPLE_TABLE
        q = select(*(table.c[c] for c in names)).where(table.c.run_id == run_id)
        if lap is not None:
            q = q.where(table.c.lap == lap)
        q = q.order_by(table.c.lap, table.c.t)
        with self._tx() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            rows = s.execute(q).all()
        if not rows:
            return {c: [] for c in names}
        return {c: list(col) for c, col in zip(names, zip(*rows))}
