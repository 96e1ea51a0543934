"""The store's runs (a part of `server.db.store.Store`, which mixes it in): their creation,
status, notes and tags, and the owners' heartbeats that tell a live run from one a dead
process left behind (`abort_stale_runs`). The rules are in store.py's docstring.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping, Sequence
from datetime import timezone
from typing import Any

from sqlalchemy import case, delete, select, update
from sqlalchemy.orm import Session

from server.db import run_reads
from server.db.models import ACTIVE_STATUSES, RUN_STATUSES, TERMINAL_STATUSES, Run, Track, utcnow
from server.db.rows import finite, no_nul, require_dict, require_text, run_dict
from server.db.run_reads import require_tags
from server.db.unit_of_work import StoreBase
from server.errors import Conflict, InvalidInput, NotFound

STALE_RUN_ERROR = "server stopped during the run"
# Not queued again at the next start, on purpose: a run that starts by itself after a restart
# could set a real robot moving with nobody watching. Its parameters are stored; start it again.
STALE_QUEUED_ERROR = ("server stopped while the run was queued: it never drove, and it is not started again by "
                      "itself after a restart (a robot must not start unattended); start it again")
HEARTBEAT_TIMEOUT_S = 30.0  # an owner's heartbeat older than this: the owner is gone


def process_owner() -> str:
    """This process as a run's owner: "host:pid"."""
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


class RunStore(StoreBase):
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
            owner=process_owner(),
        )  # fmt: skip
        with self.transaction() as s:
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
        with self.transaction() as s:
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
        with self.transaction() as s:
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
        with self.transaction() as s:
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
        with self.transaction() as s:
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
        with self.transaction() as s:
            return run_reads.count_runs(s, track_id=track_id, plant=plant, roll=roll, status=status, tags=tags)

    def delete_run(self, run_id: int) -> bool:
        """Delete a run with its laps and samples; False when absent; a live run: Conflict."""
        with self.transaction() as s:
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
        with self.transaction() as s:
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
            with self.transaction() as s:
                return s.execute(
                    update(Run).where(Run.id.in_(ids), Run.status.in_(ACTIVE_STATUSES)).values(heartbeat_at=utcnow())
                ).rowcount
        finally:
            self._uncounted.on = False
