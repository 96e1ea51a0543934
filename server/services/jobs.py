"""Background jobs with progress; today one kind: computing (and saving) a track's raceline.

`submit_raceline(track_id)` returns a job id at once; `get(job_id)` is
{"id", "kind", "track_id", "status": queued|running|done|failed, "progress": 0..1,
"message", "error", "result", "created_at", "finished_at"}. Progress comes from
`optimize_raceline`'s callback (per phase and per IPOPT iteration) and never goes back.
Jobs live in memory (the newest `keep`); their results (racelines) are in the store.
Job ids are "job-" and 12 random hex digits: unique across restarts and servers, so an id a
client kept from an earlier process never names another job.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid
from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from controller.params import Params, ParamsError
from controller.run_build import build_run_params

from server.errors import InvalidInput, NotFound
from server.services.racelines import Racelines

log = logging.getLogger(__name__)


class JobManager:
    def __init__(self, store, racelines: Racelines | None = None, max_workers: int = 1, keep: int = 200):
        self.store = store
        self.racelines = racelines or Racelines(store)
        self._pool = ThreadPoolExecutor(max_workers=max_workers, thread_name_prefix="job")
        self._lock = threading.Lock()
        self._jobs: OrderedDict[str, dict[str, Any]] = OrderedDict()
        self._done: dict[str, threading.Event] = {}
        self._keep = keep

    def submit_raceline(self, track_id: int, params: dict | None = None, v_max: float | None = None,
                        force: bool = True) -> str:
        """Queue the raceline optimization of a stored track; the job id.

        force: recompute even if a stored raceline fits the parameters (the default: asking
        for a job means asking for a computation)."""
        try:
            p = build_run_params(overrides=params, v_max=v_max)  # a raceline is computed for runs: their rules
        except ParamsError as exc:
            raise InvalidInput(str(exc)) from None
        self.racelines.track(track_id, p)  # NotFound / InvalidInput now, not in the job
        with self._lock:
            job_id = f"job-{uuid.uuid4().hex[:12]}"
            while job_id in self._jobs:  # 48 random bits: a repeat is not expected, but cheap to rule out
                job_id = f"job-{uuid.uuid4().hex[:12]}"
            self._jobs[job_id] = {
                "id": job_id, "kind": "raceline", "track_id": track_id, "status": "queued", "progress": 0.0,
                "message": "queued", "error": None, "result": None, "created_at": time.time(), "finished_at": None,
            }
            self._done[job_id] = threading.Event()
            while len(self._jobs) > self._keep:
                old, job = next(iter(self._jobs.items()))
                if job["status"] not in ("done", "failed"):
                    break
                self._jobs.popitem(last=False)
                self._done.pop(old, None)
        self._pool.submit(self._run_raceline, job_id, track_id, p, force)
        return job_id

    def get(self, job_id: str) -> dict[str, Any]:
        with self._lock:
            job = self._jobs.get(job_id)
            if job is None:
                raise NotFound(f"job {job_id} not found")
            return dict(job)

    def list(self) -> list[dict[str, Any]]:
        with self._lock:
            return [dict(j) for j in self._jobs.values()]

    def wait(self, job_id: str, timeout: float | None = None) -> dict[str, Any]:
        with self._lock:
            done = self._done.get(job_id)
        if done is None:
            raise NotFound(f"job {job_id} not found")
        done.wait(timeout)
        return self.get(job_id)

    def shutdown(self, wait: bool = True) -> None:
        """Cancel queued jobs (failed: cancelled) and wait for the running one."""
        self._pool.shutdown(wait=wait, cancel_futures=True)
        with self._lock:
            for job_id, job in self._jobs.items():
                if job["status"] == "queued":
                    job.update(status="failed", error="cancelled: server shut down", finished_at=time.time())
                    self._done[job_id].set()

    def _update(self, job_id: str, **fields) -> None:
        with self._lock:
            job = self._jobs.get(job_id)
            if job is not None:
                if "progress" in fields:  # monotone: a retry from another guess does not go back
                    fields["progress"] = max(job["progress"], min(1.0, float(fields["progress"])))
                job.update(fields)

    def _run_raceline(self, job_id: str, track_id: int, params: Params, force: bool) -> None:
        self._update(job_id, status="running", message="starting")
        try:
            _, rl, computed = self.racelines.ensure(
                track_id, params, progress=lambda f, m: self._update(job_id, progress=f, message=m), force=force)
            saved = self.store.get_raceline(track_id) or {}
            self._update(job_id, status="done", progress=1.0, finished_at=time.time(),
                         message=f"done: lap {rl.lap_time_s:.3f} s",
                         result={"track_id": track_id, "raceline_id": saved.get("id"), "computed": computed,
                                 "lap_time_s": float(rl.lap_time_s), "length_m": float(rl.length_m),
                                 "solve_time_s": float(rl.solve_time_s), "iterations": int(rl.iterations),
                                 "solver_status": rl.status})
        except Exception as exc:  # noqa: BLE001 - a job reports its failure, it never raises
            log.exception("job %s failed", job_id)
            self._update(job_id, status="failed", error=f"{type(exc).__name__}: {exc}", finished_at=time.time(),
                         message="failed")
        finally:
            with self._lock:
                done = self._done.get(job_id)
            if done is not None:
                done.set()
