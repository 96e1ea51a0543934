"""Heavy requests off the server's threads: run reports (every format), comparisons and their
reports, delivery identifications, lap comparisons (GET /api/compare/laps) and a study's Parquet
file run in a bounded pool of worker processes.

Rendering a PDF or identifying a delivery is CPU-bound Python: on the server's threads it holds
the GIL, and 40 of them at once starved everything else in the process (the event loop that
answers the e-stop and /api/health took seconds to get a turn). In worker processes the server
keeps its GIL; each worker opens its own Store on the server's database URL.

Admission: at most `workers + queue` heavy requests are in progress or waiting; past that a
request is refused at once with TooBusy (429, `Retry-After`), never queued without bound.
`close()` terminates the workers whatever they are doing (the server stops within seconds).
The workers run at nice +10: on a small machine the CPU goes to the server's event loop (the
e-stop, health, reads) and the run processes first.
A database in memory (`sqlite://`) is not shared with other processes: its jobs run on a
thread of the server instead.
"""

from __future__ import annotations

import asyncio
import multiprocessing as mp
import threading
from typing import Any, Callable

from server.errors import Conflict, InvalidInput, NotFound, TooBusy

RETRY_AFTER_S = 2
WORKER_NICE = 10  # background work: every interactive thing of the server goes first
_STORES: dict[str, Any] = {}  # a worker process's own Store per database URL


def _background() -> None:
    """A worker's start: below the server on the CPU (nice +10), so a render never delays the
    event loop that answers the e-stop and /api/health, nor the run processes."""
    import os

    try:
        os.nice(WORKER_NICE)
    except OSError:
        pass


def _call(database_url: str, job: Callable, args: tuple) -> Any:
    """In a worker: the job on this process's Store of the database."""
    from server.db.store import Store

    store = _STORES.get(database_url)
    if store is None:
        store = _STORES[database_url] = Store(database_url, migrate=False)
    return job(store, *args)


class HeavyWork:
    def __init__(self, database_url: str, workers: int = 2, queue: int = 6):
        from server.db.engine import is_sqlite_memory, normalize_url

        self.database_url = database_url
        self.workers, self.capacity = max(1, workers), max(1, workers) + max(0, queue)
        self.in_process = is_sqlite_memory(normalize_url(database_url))
        self.in_flight = 0  # heavy requests in progress or waiting for a worker
        self._pool = None
        self._lock = threading.Lock()

    def _workers(self):
        with self._lock:  # started on the first heavy request: a server that renders none pays nothing
            if self._pool is None:
                self._pool = mp.get_context("spawn").Pool(self.workers, initializer=_background)
            return self._pool

    def full(self) -> bool:
        return self.in_flight >= self.capacity

    def admit(self) -> bool:
        """Take a place (False: none left); `release()` gives it back."""
        with self._lock:
            if self.in_flight >= self.capacity:
                return False
            self.in_flight += 1
            return True

    def release(self) -> None:
        with self._lock:
            self.in_flight = max(0, self.in_flight - 1)

    def busy(self) -> TooBusy:
        return TooBusy(f"{self.capacity} heavy requests (reports, comparisons, deliveries, Parquet files) are already in "
                       f"progress or waiting: try again in a few seconds", retry_after=RETRY_AFTER_S)

    async def run(self, job: Callable, *args) -> Any:
        """`job(store, *args)` in a worker process (a module-level function: it is pickled)."""
        if not self.admit():
            raise self.busy()
        try:
            if self.in_process:
                from starlette.concurrency import run_in_threadpool

                return await run_in_threadpool(_call, self.database_url, job, args)
            loop = asyncio.get_running_loop()
            done = loop.create_future()

            def settle(fn, value):
                loop.call_soon_threadsafe(lambda: done.done() or fn(value))

            self._workers().apply_async(_call, (self.database_url, job, args),
                                        callback=lambda v: settle(done.set_result, v),
                                        error_callback=lambda e: settle(done.set_exception, e))
            return await done
        finally:
            self.release()

    def close(self) -> None:
        with self._lock:
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.terminate()  # SIGTERM to each worker now, whatever it renders
            pool.join()


# --------------------------------------------------------------------------- the jobs (in a worker)

def _document(store, run_id: int) -> dict:
    from server.services.documents import run_document

    run = store.get_run(run_id)
    if run is None:
        raise NotFound(f"run {run_id} not found")
    return run_document(store, run)


def run_report(store, run_id: int, fmt: str) -> tuple[bytes, str, str]:
    from server.reports import build_run_report

    doc = _document(store, run_id)
    if not doc["samples"]:
        why = doc["meta"]["status"] + (f": {doc['summary'].get('error')}" if doc["summary"].get("error") else "")
        raise Conflict(f"run {run_id} has no samples ({why}): it ended before it drove, so there is no "
                       f"report of it; its parameters and status are at GET /api/runs/{run_id}")
    raceline = None
    if fmt == "mcap":  # the recording's scene draws the track's raceline, where one is stored for it
        from server.services.racelines import stored_raceline_fits

        track_id = store.get_run(run_id)["track_id"]
        row, track_row = store.get_raceline(track_id), store.get_track(track_id)
        raceline = row["data"] if row is not None and track_row is not None and stored_raceline_fits(track_row, row) \
            else None
    return build_run_report(doc, fmt, raceline=raceline)


def _compared(store, a: int, b: int) -> tuple[dict, dict, dict]:
    from controller.laps import LapsError, compare
    from controller.params import ParamsError
    from server.reports.ltr_kinds import with_ltr_kinds

    da, db = _document(store, a), _document(store, b)
    try:
        return da, db, with_ltr_kinds(da, db, compare(da, db))
    except (LapsError, ParamsError) as exc:
        raise InvalidInput(f"cannot compare runs {a} and {b}: {exc}") from None


def comparison(store, a: int, b: int) -> dict:
    from server.services.compare_view import compare_view

    da, db, cmp = _compared(store, a, b)
    return cmp | compare_view(da, db, cmp)


def comparison_report(store, a: int, b: int, fmt: str) -> tuple[bytes, str, str]:
    from server.reports import build_compare_report

    da, db, cmp = _compared(store, a, b)
    return build_compare_report(da, db, cmp, fmt)


def delivery(store, run_id: int) -> dict:
    """The run's delivered command identified from its telemetry (server.services.delivery)."""
    from server.services.delivery import run_delivery

    return run_delivery(store, run_id)


def laps_comparison(store, ids: list[int], picks: list, ref, channel: str, hist: str, sectors: int, points: int,
                    bins: int) -> dict:
    """GET /api/compare/laps: the picked laps against the reference, with each track's outline."""
    from server.services.documents import run_document
    from server.services.lap_compare import compare_laps, track_outline

    docs, tracks, outlines = {}, {}, {}
    for rid in ids:
        run = store.get_run(rid)
        if run is None:
            raise NotFound(f"run {rid} not found")
        docs[rid] = run_document(store, run)
        track = store.get_track(run["track_id"])
        tracks[rid] = {"id": track["id"], "version": track.get("version")}
        if track["id"] not in outlines:
            outlines[track["id"]] = {"name": track["name"], "version": track.get("version"),
                                     **track_outline(track["data"])}
    out = compare_laps(docs, picks, ref, channel, hist, sectors, points, bins, tracks)
    return out | {"tracks": {str(k): v for k, v in outlines.items()}}


def study_parquet(store, study_id: int) -> tuple[bytes, str, str]:
    """The study's result table (every session's runs) as Parquet, as `rollrace study` writes it."""
    from controller.study import parquet_name, results_parquet
    from server.db.studies import StudyStore

    studies = StudyStore(store)
    st = studies.get_study(study_id) if 0 < study_id < 2**63 else None
    if st is None:
        raise NotFound(f"no study {study_id}")
    axes = list((st.get("spec") or {}).get("axes") or {})
    data, _ = results_parquet(studies.study_runs(study_id), axes, study_id, st["name"])
    return data, "application/vnd.apache.parquet", parquet_name(study_id, st["name"])


def worker_pid(store) -> int:
    """Where a job runs (tests, and a look at a live server's pool)."""
    import os

    return os.getpid()
