"""The run manager's health and heartbeat: a housekeeping thread that probes the store every
HEALTH_EVERY_S and stamps the manager's active runs' `heartbeat_at` every `heartbeat_s`, and
the health report built from its last probe, the store writer's backlog and the manager's
threads, so that `GET /api/health` never waits for the database.

Owners hold a heartbeat so that `Store.abort_stale_runs` (when a manager starts) aborts only
runs whose heartbeat is older than the timeout (or absent) and whose owner is not a live local
process: two servers on one database do not abort each other's live runs.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence

from server.errors import FailureLog
from server.services.writer import StoreWriter

log = logging.getLogger(__name__)

HEALTH_EVERY_S = 1.0  # the background store probe behind health()


def probe_store(store) -> dict:
    """The store's own health (`Store.health`), or why it could not give it; never raises."""
    try:
        return store.health()
    except Exception as exc:  # noqa: BLE001 - health reports, never raises
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}"}


class Housekeeper:
    """The thread that keeps `probe` fresh and the active runs' heartbeat stamped; it never
    dies (a failure is logged once per streak, FailureLog)."""

    def __init__(self, store, heartbeat_s: float, active_ids: Callable[[], list[int]],
                 name: str = "run-housekeeping"):
        self.store = store
        self.heartbeat_s = heartbeat_s
        self._active_ids = active_ids
        self.probe: tuple[float, dict] = (time.monotonic(), probe_store(store))  # (when, the answer)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self.thread.start()

    def database_away(self) -> str | None:
        """Why the last probe (<= HEALTH_EVERY_S old) failed; None while the store answers. No
        query: cheap enough for every request's admission."""
        _, db = self.probe
        return None if db.get("ok") else str(db.get("error", "no answer"))

    def close(self, timeout: float = 5.0) -> None:
        self._stop.set()
        self.thread.join(timeout)

    def _run(self) -> None:
        next_beat = time.monotonic() + self.heartbeat_s
        failures = FailureLog(log, "run manager housekeeping")
        while not self._stop.wait(min(HEALTH_EVERY_S, self.heartbeat_s)):
            try:
                self.probe = (time.monotonic(), probe_store(self.store))
                if time.monotonic() >= next_beat:
                    next_beat = time.monotonic() + self.heartbeat_s
                    ids = self._active_ids()
                    if ids:
                        self.store.heartbeat(ids)
                failures.ok()
            except Exception as exc:  # noqa: BLE001 - the housekeeper never dies
                failures.failed(exc)


def health_report(probe: tuple[float, dict], writer: StoreWriter, threads: Sequence[threading.Thread], *,
                  closed: bool, active: int, processes: int) -> dict:
    """{"status": "ok" | "degraded", "reason", "db", "runs"}: from the last background probe
    of the store (<= HEALTH_EVERY_S old), the writer's backlog and the threads; no query.
    `closed`: the manager is shut down (its threads ended on purpose)."""
    at, db = probe
    reasons = []
    age = time.monotonic() - at
    if not db.get("ok"):
        reasons.append(f"database unavailable: {db.get('error', 'no answer')}")
    elif age > 5 * HEALTH_EVERY_S + 5.0:
        reasons.append(f"database probe has not answered for {age:.0f} s")
    if writer.outage is not None:
        reasons.append(f"{writer.pending()} write(s) waiting for the database: {writer.outage}")
    if not closed:
        dead = [t.name for t in threads if not t.is_alive()]
        if dead:
            reasons.append(f"dead threads: {', '.join(dead)}")
    return {"status": "degraded" if reasons else "ok", "reason": "; ".join(reasons) or None, "db": db,
            "runs": {"active": active, "processes": processes, "writes_pending": writer.pending()}}
