"""The server's study launcher (`server.services.study_jobs.StudyLauncher`), made here because
only this layer knows the study driver (`rollrace.study`).

`launch` opens the study in the server's process (spec, points, track and the study row are
checked there, so a bad spec is a 422, not a dead background job), then starts the driver:

- `in_process=False` (the server's): a process of its own, `python -m rollrace.study_launcher`,
  which runs `rollrace.study.run_study` with the executor (Ray by default: `ray.init` and its
  workers stay out of the server's process; RAY_ADDRESS names a cluster). Its output goes to
  `<data_dir>/studies/logs/study-<id>.log`. `close` interrupts it (SIGINT: the driver marks the
  study incomplete, and the next POST of the same spec resumes it).
- `in_process=True`: a thread of the caller, for tests and debugging (with "sequential", the
  study's real code without Ray and without a second interpreter).

A driver that ends without marking its study (killed) leaves it `running` in the database: the
launcher marks it `incomplete` when it sees the driver gone. Ray is imported by neither the
server nor this module: `make run` needs no Ray; with the ray executor and no Ray installed,
starting a study is Unavailable (503).
"""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from server.errors import Conflict, InvalidInput, ServiceError, Unavailable

NO_RAY = ("Ray is not installed on this server (pip install 'ray[default]==2.60.0'), or set "
          "ROLLRACE_STUDY_EXECUTOR=pool or sequential to run studies here without it")


class StudyLauncher:
    def __init__(self, database_url: str, data_dir: str | Path = "data", executor: str = "ray", *,
                 in_process: bool = False, address: str | None = None, num_cpus: int | None = None,
                 max_retries: int = 3, workers: int = 2):
        from rollrace.study import EXECUTORS, absolute_url

        if executor not in EXECUTORS:
            raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
        self.database_url = absolute_url(database_url)  # the driver process shares no working directory
        self.dir = Path(data_dir).resolve()
        self.executor, self.in_process = executor, in_process
        self.options = {"address": address, "num_cpus": num_cpus, "max_retries": max_retries, "workers": workers}
        self._lock = threading.Lock()
        self._drivers: dict[int, dict[str, Any]] = {}  # study id -> driver state (see `driver`)

    def unavailable(self) -> str | None:
        if self.executor == "ray" and importlib.util.find_spec("ray") is None:
            return NO_RAY
        return None

    def driver(self, study_id: int) -> dict[str, Any] | None:
        with self._lock:
            d = self._drivers.get(study_id)
            return None if d is None else {k: v for k, v in d.items() if not k.startswith("_")}

    def _check_name(self, spec_path: Path) -> None:
        """A study of this name with another spec is a Conflict (409), not a bad spec."""
        from controller.study import load_spec
        from rollrace.study import identity, read_track
        from server.db.store import Store
        from server.db.study_reads import study_by_name

        spec = load_spec(spec_path)
        name, data = read_track(spec)
        with Store(self.database_url, migrate=False) as store:
            there = study_by_name(store, spec.name)
        if there is not None and there["spec"] != identity(spec, name, data):
            raise Conflict(f"a study named '{spec.name}' exists with another spec (study {there['id']}); "
                           f"give this one another name")

    def launch(self, spec_path: Path) -> dict[str, Any]:
        from controller.study import StudyError
        from rollrace.study import StopFlag, parquet_name, prepare

        with self._lock:  # one check-and-start at a time: a study never gets two drivers here
            try:
                self._check_name(spec_path)
                prep = prepare(spec_path, self.database_url, self.dir / "racelines")
            except StudyError as exc:
                raise InvalidInput(str(exc)) from None
            sid = prep.study["id"]
            if self._drivers.get(sid, {}).get("alive"):
                raise Conflict(f"study {sid} ('{prep.spec.name}') is already running on this server")
            parquet = self.dir / "studies" / parquet_name(prep)
            d = {"mode": "thread" if self.in_process else "process", "executor": self.executor, "alive": True,
                 "exit_code": None, "error": None, "summary": None, "parquet": str(parquet), "log": None,
                 "_stop": StopFlag()}
            self._drivers[sid] = d
            try:
                if self.in_process:
                    threading.Thread(target=self._run_thread, args=(prep, parquet, d), name=f"study-{sid}",
                                     daemon=True).start()
                else:
                    self._start_process(sid, spec_path, parquet, d)
            except OSError as exc:
                d.update(alive=False, error=f"the study driver could not start: {exc}")
                self._mark_incomplete(sid)
                raise Unavailable(d["error"]) from None
            return prep.study

    # --- drivers ----------------------------------------------------------------------------
    def _run_thread(self, prep, parquet: Path, d: dict) -> None:
        from rollrace.study import run_study

        try:
            summary = run_study(prep, self.executor, parquet=parquet, stop=d["_stop"], **self.options)
            with self._lock:
                d.update(alive=False, exit_code=0, summary=summary)
        except BaseException as exc:  # noqa: BLE001 - reported on GET, never raised in a thread
            with self._lock:
                d.update(alive=False, exit_code=1, error=" ".join(f"{type(exc).__name__}: {exc}".split())[:300])
            self._mark_incomplete(prep.study["id"])

    def _start_process(self, sid: int, spec_path: Path, parquet: Path, d: dict) -> None:
        log = self.dir / "studies" / "logs" / f"study-{sid}.log"
        log.parent.mkdir(parents=True, exist_ok=True)
        job = {"spec": str(spec_path), "database_url": self.database_url, "executor": self.executor,
               "raceline_dir": str(self.dir / "racelines"), "parquet": str(parquet), **self.options}
        with open(log, "ab") as out:
            proc = subprocess.Popen([sys.executable, "-m", "rollrace.study_launcher", json.dumps(job)],
                                    stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT)
        d.update(log=str(log), pid=proc.pid, _proc=proc)
        threading.Thread(target=self._watch, args=(sid, proc, log, d), name=f"study-{sid}-watch", daemon=True).start()

    def _watch(self, sid: int, proc: subprocess.Popen, log: Path, d: dict) -> None:
        rc = proc.wait()
        summary, error = None, None
        lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()] if log.exists() else []
        if lines and lines[-1].startswith("{"):
            try:
                summary = json.loads(lines[-1])
            except ValueError:
                pass
        if rc != 0 and summary is None:
            error = (lines[-1].strip() if lines else f"the study driver exited with code {rc}")[:300]
        with self._lock:
            d.update(alive=False, exit_code=rc, summary=summary, error=error)
        self._mark_incomplete(sid)

    def _mark_incomplete(self, sid: int) -> None:
        """A driver gone while its study still says running: it did not finish (resumable)."""
        from server.db.store import Store
        from server.db.studies import StudyStore

        try:
            with Store(self.database_url, migrate=False) as store:
                studies = StudyStore(store)
                st = studies.get_study(sid)
                if st is not None and st["status"] == "running":
                    studies.set_status(sid, "incomplete")
        except ServiceError:
            pass  # the database is away: the next launch of the study sets its status anyway

    def estop(self, reason: str = "e-stop") -> list[int]:
        """Stop every study driving now: no point starts, the points driving end at their next
        tick (not stored), the study is marked stopped with `reason`. Signals only (a thread's
        flag, a driver process's SIGUSR1): returns at once with the studies signalled."""
        # No lock: a launch holds it while its prepare waits on the database; a copy of the
        # dict is one atomic step.
        alive = [(sid, d) for sid, d in list(self._drivers.items()) if d.get("alive")]
        for _, d in alive:
            if "_proc" in d:
                try:
                    d["_proc"].send_signal(signal.SIGUSR1)
                except OSError:  # it ended meanwhile
                    pass
            else:
                d["_stop"].stop(reason)
        return [sid for sid, _ in alive]

    def close(self, timeout_s: float = 15.0) -> None:
        with self._lock:
            procs = [(sid, d["_proc"]) for sid, d in self._drivers.items() if d.get("alive") and "_proc" in d]
        for _, p in procs:
            p.send_signal(signal.SIGINT)  # the driver's own KeyboardInterrupt path: study marked incomplete
        deadline = time.monotonic() + timeout_s
        for sid, p in procs:
            # Again now and then: a SIGINT that lands inside a CasADi solve comes back as that
            # solve's error and the run goes on. A kill is safe too: a run is stored whole or not.
            while p.poll() is None and time.monotonic() < deadline:
                try:
                    p.wait(0.5)
                except subprocess.TimeoutExpired:
                    p.send_signal(signal.SIGINT)
            if p.poll() is None:
                p.kill()
                p.wait()
            self._mark_incomplete(sid)


def main(argv: list[str]) -> int:
    """The driver process: prepare (the study exists; this resumes it) and run; the summary as
    the last line of output (the launcher reads it)."""
    from controller.study import StudyError
    from rollrace.study import StopFlag, prepare, run_study

    job = json.loads(argv[0])
    stop = StopFlag()

    def interrupt(signum, frame):  # the launcher's signal: at once where Python runs, else at the next tick
        stop.stop("e-stop" if signum == signal.SIGUSR1 else None)  # SIGUSR1: the server's e-stop
        raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
        signal.signal(sig, interrupt)
    try:
        prep = prepare(job["spec"], job["database_url"], job["raceline_dir"])
        summary = run_study(prep, job["executor"], address=job.get("address"), num_cpus=job.get("num_cpus"),
                            max_retries=job.get("max_retries", 3), workers=job.get("workers", 2),
                            parquet=job["parquet"], stop=stop)
    except (StudyError, ServiceError, ConnectionError) as exc:
        print(f"error: {exc}", flush=True)
        return 2
    except KeyboardInterrupt:
        print("interrupted: the runs stored so far stay; POST the spec again to resume", flush=True)
        return 130
    print(json.dumps(summary), flush=True)
    return 0 if summary["status"] == "completed" else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
