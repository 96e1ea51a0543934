"""Study throughput: the same 16-run study (bicycle, 1 lap; roll x v_max x 4 seeds) run
sequentially, on a process pool of 2 and on a local Ray with 2 CPUs, in one invocation; and
how fast the database takes whole study runs (the ceiling of a cluster's throughput).

Each mode writes its runs to a throw-away SQLite file as a study does (one transaction per run),
with the racelines cached beforehand, so the modes differ only in how the points are executed.
Ray listens on the machine's interface address even when started locally, so its part runs in
a child process inside a network namespace that has only loopback (`unshare -n`, needs root);
where that is not possible it runs on the plain local `ray.init` and says so.

    python -m rollrace.bench.study ray OUT.json     # the Ray part alone (what the child runs)
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RUNS = 16
SPEC = """name = "bench-{mode}"
track = "{track}"
plants = ["bicycle"]
roll = ["on", "off"]
laps = 1
seeds = {{count = 4}}
[params]
plant.mocap_noise_std = 0.001  # 1 mm of mocap jitter: the seeds draw it (all 0, the 4 seeds would be one run)
[axes]
"mpc.bounds.v_max" = [2.5, 3.0]
"""


def _prepare(work: Path, mode: str):
    from rollrace.study import prepare

    spec = work / f"{mode}.toml"
    spec.write_text(SPEC.format(mode=mode, track=ROOT / "tracks" / "l_track.json"))
    return prepare(spec, f"sqlite:///{work / f'{mode}.db'}", raceline_dir=work / "racelines")


def _warm_racelines(work: Path) -> None:
    from controller.study import drive_point

    prep = _prepare(work, "warm")
    for v_max in (2.5, 3.0):  # one drive per raceline: the modes below all find them cached
        t = next(t for t in prep.tasks if t.point.v_max == v_max)
        drive_point(t.track_data, t.track_name, "bicycle", True, 1, 0, t.point.params, t.raceline_dir)


DISPATCH_TASKS = 200


def _noop(i: int) -> int:
    return i


def _dispatch_s(mode: str, pool=None) -> float:
    """Per task: submit and collect DISPATCH_TASKS empty tasks on warm workers (the executor's
    own cost per run, apart from driving)."""
    if mode == "ray":
        import ray

        remote = ray.remote(num_cpus=1)(_noop)
        ray.get([remote.remote(i) for i in range(4)])  # workers up
        t0 = time.perf_counter()
        ray.get([remote.remote(i) for i in range(DISPATCH_TASKS)])
    else:
        list(pool.map(_noop, range(4)))
        t0 = time.perf_counter()
        for f in [pool.submit(_noop, i) for i in range(DISPATCH_TASKS)]:
            f.result()
    return (time.perf_counter() - t0) / DISPATCH_TASKS


def _timed(mode: str, work: Path) -> dict:
    from rollrace.study import finish, ray_init, run_pool, run_ray, run_sequential

    prep = _prepare(work, mode)
    assert len(prep.tasks) == RUNS, len(prep.tasks)
    noop = lambda kind, info: None  # noqa: E731
    out: dict = {}
    if mode == "ray":
        import ray

        t0 = time.perf_counter()
        ray_init(num_cpus=2)
        out["startup_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = run_ray(prep.tasks, noop)
        out["wall_s"] = time.perf_counter() - t0
        out["dispatch_ms"] = 1000 * _dispatch_s("ray")
        ray.shutdown()
    else:
        t0 = time.perf_counter()
        res = run_pool(prep.tasks, noop, workers=2) if mode == "pool" else run_sequential(prep.tasks, noop)
        out["wall_s"] = time.perf_counter() - t0  # the pool's: its workers' start-up included
        if mode == "pool":
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
                out["dispatch_ms"] = 1000 * _dispatch_s("pool", pool)
    summary = finish(prep, res, work / f"{mode}.parquet", out["wall_s"])
    out.update(runs=summary["ran"], failed=summary["failed"], runs_per_min=60.0 * summary["ran"] / out["wall_s"],
               drive_s_mean=sum(r["wall_s"] for r in res.done) / max(1, len(res.done)))
    return out


def _loopback_only() -> bool:
    """True inside a network namespace whose only interface is loopback."""
    names = [n for n in os.listdir("/sys/class/net")] if os.path.isdir("/sys/class/net") else []
    return names == ["lo"]


def _ray_part(work: Path) -> dict:
    if _loopback_only():
        return {**_timed("ray", work), "network": "loopback-only namespace"}
    if os.geteuid() == 0 and shutil.which("unshare") and shutil.which("ip"):
        out = work / "ray.json"
        env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
        script = f"ip link set lo up; exec {sys.executable} -m rollrace.bench.study ray {out}"
        p = subprocess.run(["unshare", "-n", "bash", "-c", script], env=env, cwd=work, capture_output=True,
                           text=True, timeout=600)
        if not out.exists():
            return {"error": f"the Ray part failed (rc {p.returncode}): {p.stderr.strip()[-500:]}"}
        return {**json.loads(out.read_text()), "network": "loopback-only namespace (unshare -n)"}
    return {**_timed("ray", work), "network": "local ray.init on this host's interface (no unshare here)"}


def bench_study_ingest(work: Path, pg_url: str | None, n: int = 20) -> dict:
    """Whole study runs (one real run's laps and samples, one transaction each) per second."""
    from server.db.store import Store
    from server.db.studies import StudyStore
    from server.errors import ServiceError
    from server.services.studies import outcome
    from controller.study import drive_point

    prep = _prepare(work, "ingest")
    t = prep.tasks[0]
    run = drive_point(t.track_data, t.track_name, t.point.plant, t.point.roll, 1, 0, t.point.params, t.raceline_dir)
    status, error, summary = outcome(run, 1)
    samples = sum(len(cols["t"]) for _, cols in run.laps) + (len(run.tail[1]["t"]) if run.tail else 0)
    out: dict = {"samples_per_run": samples}
    for name, url in (("sqlite", f"sqlite:///{work / 'ingest-target.db'}"), ("postgresql", pg_url)):
        if url is None:
            continue
        try:
            store = Store(url)
        except ServiceError as exc:
            out[name] = {"error": str(exc)}
            continue
        try:
            studies = StudyStore(store)
            track = studies.ensure_track(t.track_name, t.track_data)
            study = studies.open_study(f"ingest-bench-{os.getpid()}-{time.time_ns()}", {"bench": True}, n)
            t0 = time.perf_counter()
            for i in range(n):
                studies.add_point_run(study["id"], f"p{i}", track_id=track["id"], plant="bicycle", roll=True, laps=1,
                                      v_max=t.point.v_max, seed=i, params=t.point.params, code_version="bench",
                                      status=status, error=error, summary=summary, lap_rows=run.laps, tail=run.tail)
            dt = time.perf_counter() - t0
            out[name] = {"runs_per_s": n / dt, "samples_per_s": n * samples / dt}
            studies.delete_study(study["id"])  # leave the database as it was
        finally:
            store.close()
    return out


def bench_study(pg_url: str | None = "postgresql://postgres@127.0.0.1:5432/test") -> dict:
    work = Path(tempfile.mkdtemp(prefix="rollrace-bench-study-"))
    try:
        _warm_racelines(work)
        r = {"runs": RUNS, "sequential": _timed("sequential", work), "pool": _timed("pool", work),
             "ray": _ray_part(work)}
        seq = r["sequential"]["wall_s"]
        for mode in ("pool", "ray"):
            if "wall_s" in r[mode]:
                r[mode]["speedup_vs_sequential"] = seq / r[mode]["wall_s"]
        if "wall_s" in r["ray"]:
            r["ray_overhead_per_run_s"] = (r["ray"]["wall_s"] - r["pool"]["wall_s"]) / RUNS
            r["ray_dispatch_overhead_ms"] = r["ray"]["dispatch_ms"] - r["pool"]["dispatch_ms"]
            # what one run costs a CPU (2 CPUs busy for the wall time), the unit of a cluster estimate
            r["ray_cpu_s_per_run"] = 2 * r["ray"]["wall_s"] / RUNS
        r["pool_cpu_s_per_run"] = 2 * r["pool"]["wall_s"] / RUNS
        r["ingest"] = bench_study_ingest(work, pg_url)
        return r
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "ray":
        os.environ.setdefault("RAY_AUTH_MODE", "disabled")  # inside a loopback-only namespace
        work = Path(tempfile.mkdtemp(prefix="rollrace-bench-ray-"))
        try:
            _warm_racelines(work)
            Path(sys.argv[2]).write_text(json.dumps(_timed("ray", work)))
        finally:
            shutil.rmtree(work, ignore_errors=True)
    else:
        print(json.dumps(bench_study(), indent=2))
