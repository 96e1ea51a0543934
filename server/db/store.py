"""The repository the services use: tracks, racelines, runs, laps and telemetry, as plain dicts.

`Store` joins its parts, each a mixin on `StoreBase` (server.db.unit_of_work: the engine, the
unit of work `transaction()`, the write generations): `TrackStore` (tracks and racelines,
track_store.py), `RunStore` (runs and heartbeats, run_store.py), `SampleStore` (laps and
samples, sample_store.py). The studies are beside it (studies.py, study_reads.py).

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

from typing import Any

from sqlalchemy import text

from server.db.engine import mask_url
from server.db.migrate import current
from server.db.rows import one_line
from server.db.run_store import HEARTBEAT_TIMEOUT_S, STALE_QUEUED_ERROR, STALE_RUN_ERROR, RunStore
from server.db.sample_store import SAMPLE_OUTPUT_COLUMNS, SampleStore
from server.db.track_store import TrackStore

__all__ = ["HEARTBEAT_TIMEOUT_S", "SAMPLE_OUTPUT_COLUMNS", "STALE_QUEUED_ERROR", "STALE_RUN_ERROR", "Store"]


class Store(TrackStore, RunStore, SampleStore):
    """Persistence for the mission-control server (SQLite or PostgreSQL, by URL)."""

    def __enter__(self) -> Store:
        return self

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
