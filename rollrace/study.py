"""`rollrace study`: a parameter study executed on Ray, every run in the lap database.

Why Ray core tasks and not Ray Tune: a study here is a fixed set of independent points (the
spec's grid and Monte-Carlo draws, expanded up front by `controller.study`), not a search that
picks the next trial from the last results, and each point must land in our database exactly
once. Core tasks give what that needs and nothing in the way: one task per point, bounded
retries when a worker or a node dies (`max_retries`), the point's key as the idempotency key
(`server.db.studies`), and resume by not submitting points whose run is stored. Tune would add
its own trial directories, checkpoints and experiment state beside the database, and a second
notion of "done" to keep in step with it.

Flow: load and check the spec (one-line StudyError), expand it into points, open the study in
the database (same name = same study; its spec must match), skip the points that have their
run, submit the rest; each task drives its point and writes its run itself (workers need the
database URL: PostgreSQL on a real cluster). A task retried after its run landed finds it and
writes nothing. At the end the study's runs, from every session, go to one Parquet file.

`ray` is imported here only when a study runs on Ray: `make run` and every other command work
without it. `executor="pool"` (a ProcessPoolExecutor) and `"sequential"` run the same tasks
without Ray, for the benchmark and for debugging.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import threading
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from controller.study import Point, StudyError, StudySpec, expand, load_spec, results
from server.db.engine import normalize_url
from server.services.studies import PointTask, check_stop, execute_point

EXECUTORS = ("ray", "pool", "sequential")
DEFAULT_MAX_RETRIES = 3  # a point whose worker (or node) died is run again at most this often

Progress = Callable[[str, dict], None]  # ("done" | "failed", {"point", ...})


@dataclass
class Prepared:
    spec: StudySpec
    points: list[Point]
    study: dict[str, Any]
    tasks: list[PointTask]
    skipped: int
    database_url: str


@dataclass
class Outcome:
    done: list[dict] = field(default_factory=list)  # execute_point's results
    failed: list[dict] = field(default_factory=list)  # {"point", "label", "error"}

    def settle(self, t: PointTask, result: Callable[[], dict], on: Progress) -> None:
        """One task's end: its result is done, its exception a failed point (which does not
        end the study: retries used up, or the point raised)."""
        try:
            r = result()
            self.done.append(r)
            on("done", r)
        except Exception as exc:  # noqa: BLE001
            f = {"point": t.point.key, "label": t.point.label(), "error": _one_line(exc)}
            self.failed.append(f)
            on("failed", f)


def absolute_url(url: str) -> str:
    """A SQLite URL with an absolute path: workers do not share the driver's working directory."""
    u = normalize_url(url)
    if u.get_backend_name() == "sqlite" and u.database and u.database != ":memory:" and not os.path.isabs(u.database):
        u = u.set(database=str(Path(u.database).resolve()))
    return u.render_as_string(hide_password=False)


def read_track(spec: StudySpec) -> tuple[str, dict[str, Any]]:
    """(name, data) of the spec's track as the server stores one, checked raceable."""
    from controller.params import Params
    from controller.track.check import load_raceable_track
    from controller.track.files import read_track_csv, read_track_json
    from controller.track.geometry import TrackError

    try:
        load_raceable_track(spec.track, Params().vehicle.robot_width_m)
        data = read_track_csv(spec.track) if spec.track.suffix.lower() == ".csv" else read_track_json(spec.track)
    except TrackError as exc:
        raise StudyError(str(exc)) from None
    data = dict(data)
    name = str(data.pop("name", "") or spec.track.stem)
    return name, data


def identity(spec: StudySpec, track_name: str, track_data: dict) -> dict[str, Any]:
    """The spec as the study records it: the track by name and content, not by file path."""
    digest = hashlib.sha1(json.dumps(track_data, sort_keys=True).encode()).hexdigest()
    return {**spec.as_dict(), "track": {"name": track_name, "sha1": digest}}


def prepare(spec_path: str | Path, database_url: str, raceline_dir: str | Path = "data/racelines") -> Prepared:
    """Everything checked and the study opened; the tasks of the points still to run."""
    from controller.runfile import code_version
    from server.db.store import Store
    from server.db.studies import StudyStore
    from server.errors import Conflict

    spec = load_spec(spec_path)
    points = expand(spec)
    track_name, track_data = read_track(spec)
    url = absolute_url(database_url)
    store = Store(url)  # migrated here, once: workers open it without migrating
    try:
        studies = StudyStore(store)
        track = studies.ensure_track(track_name, track_data)
        try:
            study = studies.open_study(spec.name, identity(spec, track_name, track_data), len(points))
        except Conflict as exc:
            raise StudyError(str(exc)) from None
        done = studies.done_points(study["id"])
    finally:
        store.close()
    version, rl_dir = code_version(), str(Path(raceline_dir).resolve())
    tasks = [PointTask(url, study["id"], track["id"], track["name"], track["data"], spec.laps, p, rl_dir, version)
             for p in points if p.key not in done]
    return Prepared(spec, points, study, tasks, len(points) - len(tasks), url)


def _one_line(exc: BaseException) -> str:
    lines = [ln for ln in str(exc).strip().splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[-1].strip() if lines else ''}"[:300]


class StopFlag(threading.Event):
    """A study's stop (its driver's signal): set, no point starts and the one driving ends at
    its next tick. With a `reason` (an e-stop) the study is marked stopped with it; without
    (Ctrl-C, the server stopping) it is incomplete: resumable either way."""

    reason: str | None = None

    def stop(self, reason: str | None = None) -> None:
        if reason and self.reason is None:
            self.reason = reason
        self.set()


def run_sequential(tasks: list[PointTask], on: Progress, stop=None) -> Outcome:
    out = Outcome()
    for t in tasks:
        check_stop(stop)
        out.settle(t, lambda: execute_point(t, stop=stop), on)
    return out


def run_pool(tasks: list[PointTask], on: Progress, workers: int = 2, stop=None) -> Outcome:
    import multiprocessing

    out = Outcome()
    # spawn: fresh interpreters, as Ray's workers are (and no fork of the driver's threads)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(execute_point, t): t for t in tasks}
        try:
            for fut in as_completed(futures):
                out.settle(futures[fut], fut.result, on)
                check_stop(stop)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)  # the points not started never start
            if stop is not None and stop.is_set():  # and the ones driving end now, stored or not at all
                for child in multiprocessing.active_children():
                    child.terminate()
            raise
    return out


def _ray_point(task: PointTask) -> dict:
    """The Ray task: execute_point, with where it ran recorded in the run's summary."""
    import ray

    ctx = ray.get_runtime_context()
    return execute_point(task, where={"ray_node": ctx.get_node_id(), "pid": os.getpid()})


def reachable(address: str, timeout_s: float = 5.0) -> None:
    """A HOST:PORT head that does not answer is one StudyError line, at once: ray.init would
    retry for minutes. Other forms (auto, ray://...) are left to Ray."""
    import socket

    m = re.fullmatch(r"\[?([^\]]+?)\]?:(\d+)", address.strip())
    if m is None:
        return
    try:
        socket.create_connection((m.group(1), int(m.group(2))), timeout=timeout_s).close()
    except OSError as exc:
        raise StudyError(f"cannot reach the Ray head at {address}: {exc.strerror or exc}") from None


def ray_init(address: str | None = None, num_cpus: int | None = None):
    """Connect: `address` (or RAY_ADDRESS) names a cluster; neither starts a local one."""
    import ray

    target = address or os.environ.get("RAY_ADDRESS")
    if target:
        reachable(target)
        return ray.init(address=target, log_to_driver=False, configure_logging=False)
    return ray.init(num_cpus=num_cpus, include_dashboard=False, log_to_driver=False, configure_logging=False)


def run_ray(tasks: list[PointTask], on: Progress, max_retries: int = DEFAULT_MAX_RETRIES, stop=None) -> Outcome:
    """The tasks on the Ray cluster this process is connected to (ray_init first)."""
    import ray

    from server.errors import Unavailable

    # Retried: a dead worker or node (max_retries), and the database away for a moment.
    # Not retried: a point whose run raised (it would raise again; it is a failed point).
    remote = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=[Unavailable])(_ray_point)
    refs = {remote.remote(t): t for t in tasks}
    out = Outcome()
    pending = list(refs)
    try:
        while pending:
            check_stop(stop)
            ready, pending = ray.wait(pending, num_returns=1, timeout=1.0)
            for ref in ready:
                out.settle(refs[ref], lambda: ray.get(ref), on)
    except BaseException:
        for ref in pending:  # the points not done are not run (a running one is stopped)
            ray.cancel(ref, force=True)
        raise
    return out


def parquet_name(prep: Prepared) -> str:
    return results.parquet_name(prep.study["id"], prep.spec.name)


def write_parquet(prep: Prepared, path: str | Path) -> tuple[Path, int]:
    """The study's runs (all sessions) as one Parquet file, one row per run; (path, rows)."""
    from server.db.store import Store
    from server.db.studies import StudyStore

    with Store(prep.database_url, migrate=False) as store:
        runs = StudyStore(store).study_runs(prep.study["id"])
    data, n_rows = results.results_parquet(runs, [a.path for a in prep.spec.axes], prep.study["id"], prep.spec.name)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path, n_rows


def finish(prep: Prepared, out: Outcome, parquet: str | Path | None, wall_s: float) -> dict[str, Any]:
    from server.db.store import Store
    from server.db.studies import StudyStore

    with Store(prep.database_url, migrate=False) as store:
        studies = StudyStore(store)
        stored = len(studies.done_points(prep.study["id"]))
        complete = stored >= len(prep.points)
        studies.set_status(prep.study["id"], "completed" if complete else "incomplete")
    path, n_rows = write_parquet(prep, parquet or Path("data/studies") / parquet_name(prep))
    statuses = dict(Counter(r["status"] for r in out.done))
    return {"study_id": prep.study["id"], "name": prep.spec.name, "points": len(prep.points),
            "skipped": prep.skipped, "submitted": len(prep.tasks),
            "ran": sum(1 for r in out.done if r["inserted"]),
            "already_stored": sum(1 for r in out.done if not r["inserted"]),
            "failed": len(out.failed), "failures": out.failed[:20], "run_statuses": statuses,
            "stored": stored, "status": "completed" if complete else "incomplete",
            "parquet": str(path), "parquet_rows": n_rows, "wall_s": round(wall_s, 3)}


def run_study(prep: Prepared, executor: str = "ray", on: Progress | None = None, *, address: str | None = None,
              num_cpus: int | None = None, max_retries: int = DEFAULT_MAX_RETRIES, workers: int = 2,
              parquet: str | Path | None = None, stop=None) -> dict[str, Any]:
    """Run a prepared study's remaining points; the summary (see `finish`). `stop` (anything
    with is_set()): once set, no further point starts and KeyboardInterrupt ends the study
    (marked incomplete, resumable), as on Ctrl-C."""
    if executor not in EXECUTORS:
        raise StudyError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    on = on or (lambda kind, info: None)
    t0 = time.perf_counter()
    out = Outcome()
    try:
        if prep.tasks and executor == "ray":
            ray_init(address, num_cpus)
            out = run_ray(prep.tasks, on, max_retries, stop=stop)
        elif prep.tasks and executor == "pool":
            out = run_pool(prep.tasks, on, workers, stop=stop)
        elif prep.tasks:
            out = run_sequential(prep.tasks, on, stop=stop)
    except BaseException:  # interrupted, or no cluster: what is stored stays, the study is resumable
        _mark_ended(prep, getattr(stop, "reason", None))
        raise
    return finish(prep, out, parquet, time.perf_counter() - t0)


def _mark_ended(prep: Prepared, reason: str | None = None) -> None:
    """Incomplete, or stopped with the reason (an e-stop)."""
    from server.db.store import Store
    from server.db.studies import StudyStore
    from server.errors import ServiceError

    try:
        with Store(prep.database_url, migrate=False) as store:
            StudyStore(store).set_status(prep.study["id"], "stopped" if reason else "incomplete", reason=reason)
    except ServiceError:
        pass  # the database is away too; the next run marks it
