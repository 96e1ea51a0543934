"""The e-stop under load, through a real server (`rollrace serve`): two live real-time runs, then
`POST /api/estop`, with
  * no load;
  * "heavy": 40 concurrent anonymous heavy reads (run reports as PDF and HTML, a comparison, a
    delivery identification; four `wrk` processes of 10 connections) for the whole round;
  * "heavy+locked": the same with another process holding the SQLite write lock;
  * "heavy+pg-down": the same on PostgreSQL, stopped (`pg_ctl stop -m immediate`, as a crash)
    a second before the e-stop and started again after the round. The cluster is the bench's
    own (rollrace.bench.private_pg: initdb in a temporary directory, a free port; always stopped
    and removed at the end), never the machine's; without PostgreSQL's binaries the scenario is
    skipped, saying why.
The first three run on one server on SQLite, the last on a second server on the private cluster.
Per e-stop: how long the answer took, how long after it was sent each run's last stored sample
was (`last_sample_ms`: its sample time mapped to the wall clock by the live stream, whose samples
arrive no earlier than they were made: the smallest arrival - t is the offset, within a few ms),
the runs' MPC deadline misses before the stop, and `/api/health` p99 during the load (wrk).
20 e-stops per scenario by default (`rounds`), each ending two fresh live runs.

`baseline`: a checkout of the old design (the e-stop a sync route on the thread pool, behind the
token, waiting up to 1 s for the records) is measured the same way in the same run (its own
SQLite file, its own database on the private cluster): the ratios compare the two.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from rollrace.bench import private_pg
from rollrace.bench.server_load import wrk
from rollrace.bench.process import free_port, kill, start_server

TOKEN = "bench-estop-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
GOALS = {"answer_p99_ms": 100.0, "last_sample_ms": 50.0, "health_p99_ms": 100.0, "deadline_misses": 0}
SCENARIOS = ("none", "heavy", "heavy+locked", "heavy+pg-down")
PG_SCENARIO = "heavy+pg-down"
ANSWER_TIMEOUT_S = 60.0  # an e-stop with no answer by then is counted at this time, HTTP status 0
LOCKER = ("import sqlite3, sys, time\nc = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
          "c.execute('BEGIN IMMEDIATE'); c.execute('UPDATE tracks SET name = name')\n"
          "print('locked', flush=True); time.sleep(float(sys.argv[2])); c.execute('ROLLBACK')\n")


def _wait(base: str, rid: int, done, timeout: float = 120.0) -> dict:
    t0, run = time.monotonic(), {"status": "no answer"}
    while time.monotonic() - t0 < timeout:
        try:
            r = httpx.get(f"{base}/api/runs/{rid}", timeout=30)
        except httpx.TimeoutException:  # a server that does not answer under load: asked again
            continue
        if r.status_code == 200:  # a 503 while the database is away: asked again
            run = r.json()
            if done(run):
                return run
        time.sleep(0.1)
    raise RuntimeError(f"run {rid}: {run['status']} after {timeout:.0f} s")


def _healthy(base: str, timeout: float = 120.0) -> None:
    """Until /api/health says ok: a round after an outage starts on a server that is back."""
    t0 = time.monotonic()
    while _health_status(base) != "ok":
        if time.monotonic() - t0 > timeout:
            raise RuntimeError(f"the server is not healthy {timeout:.0f} s after the round")
        time.sleep(0.2)


def _health_status(base: str) -> str:
    try:
        return httpx.get(f"{base}/api/health", timeout=30).json().get("status", "?")
    except httpx.TimeoutException:
        return "no answer"


class _Stream(threading.Thread):
    """A run's live socket: the smallest (arrival - sample t), the run's clock on the wall."""

    def __init__(self, port: int, rid: int):
        super().__init__(daemon=True)
        self.url, self.offset = f"ws://127.0.0.1:{port}/api/live/{rid}", float("inf")

    def run(self) -> None:
        from websockets.sync.client import connect

        try:
            with connect(self.url, open_timeout=30) as ws:
                for text in ws:
                    msg = json.loads(text)
                    if msg.get("type") == "sample":
                        self.offset = min(self.offset, time.time() - msg["sample"]["t"])
                    elif msg.get("type") == "final":
                        return
        except Exception:  # noqa: BLE001 - a closed socket ends the measurement
            return


class _Locked:
    """Another process holds the SQLite write lock from `begin()` for 6 s."""

    def __init__(self, db: Path):
        self.db, self.proc = db, None

    def begin(self) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", LOCKER, str(self.db), "6"], stdout=subprocess.PIPE,
                                     text=True)
        self.proc.stdout.readline()

    def end(self) -> None:
        if self.proc is not None:
            self.proc.wait(30)


class _PostgresDown:
    """The private cluster stopped at `begin()`, started again at `end()`."""

    def __init__(self, pg: "private_pg.PrivatePostgres"):
        self.pg = pg

    def begin(self) -> None:
        self.pg.stop()
        # The e-stop meets the outage as it stands (the store's connections broken, the writer
        # retrying, health degraded), not the moment of the crash.
        time.sleep(1.0)

    def end(self) -> None:
        if not self.pg.running:
            self.pg.start()


def _round(base: str, port: int, tid: int, load: list[str], outage=None) -> dict:
    runs = [httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 50, "realtime": True}, headers=AUTH,
                       timeout=60).json()["id"] for _ in range(2)]
    streams = [_Stream(port, r) for r in runs]
    for s in streams:
        s.start()
    for r in runs:  # driving for a second: the process start is not the steady state
        _wait(base, r, lambda x: (x.get("live") or {}).get("sim_time_s", 0.0) >= 1.0)
    loaders = [subprocess.Popen(["wrk", "-t1", "-c10", "-d8s", base + path], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL) for path in load]
    health: dict = {}
    prober = threading.Thread(target=lambda: health.update(wrk(base + "/api/health", 2, 6.0)), daemon=True)
    if load:
        prober.start()
        time.sleep(2.0)
    try:
        if outage is not None:
            outage.begin()
        with httpx.Client(timeout=ANSWER_TIMEOUT_S) as client:  # made before: building one costs ~15 ms
            with contextlib.suppress(httpx.TimeoutException):  # and connected, if the server answers at all
                client.get(f"{base}/api/health", timeout=5.0)
            sent = time.time()
            t0 = time.perf_counter()
            try:
                status = client.post(f"{base}/api/estop", headers=AUTH).status_code
            except httpx.TimeoutException:  # the old design under load: no answer is a figure, not a crash
                status = 0
            answer_ms = (time.perf_counter() - t0) * 1e3
        for p in loaders:
            p.wait(30)
        if load:
            prober.join(30)
    finally:
        if outage is not None:
            outage.end()
    ends = [_wait(base, r, lambda x: x["status"] not in ("queued", "running")) for r in runs]
    last_ms, misses = [], 0
    for r, s, run in zip(runs, streams, ends):
        t_last = httpx.get(f"{base}/api/runs/{r}/samples", timeout=60).json()["t"][-1]
        last_ms.append((s.offset + t_last - sent) * 1e3 if math.isfinite(s.offset) else None)
        misses += int((run.get("summary") or {}).get("deadline_misses", 0))
    _healthy(base)
    return {"answer_ms": answer_ms, "status": status, "last_sample_ms": _max(last_ms),
            "deadline_misses": misses, "stopped": [e["status"] for e in ends],
            # wrk prints a zero latency when no request came back at all: that is no answer, not 0 ms
            "health_p99_ms": health.get("p99_ms") if health.get("rps", 0.0) > 0 else None}


def _scenarios(root: Path, db_url: str, data_dir: Path, names: list[str], rounds: int, outage_of) -> dict:
    """One server of the checkout `root` on `db_url`; each scenario of `names` `rounds` times.
    outage_of(name): what disturbs the database in that scenario's rounds (None: nothing)."""
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    proc = start_server(db_url, port, TOKEN, env={"ROLLRACE_DATA_DIR": str(data_dir)}, root=root)
    try:
        tid = httpx.get(f"{base}/api/tracks").json()[0]["id"]
        pair = [httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 2, "roll": roll}, headers=AUTH,
                           timeout=60).json()["id"] for roll in (True, False)]
        for r in pair:
            _wait(base, r, lambda x: x["status"] == "completed", 300)
        a, b = pair
        load = [f"/api/runs/{a}/report.pdf", f"/api/runs/{a}/report.html", f"/api/compare?a={a}&b={b}",
                f"/api/runs/{a}/delivery"]
        out = {}
        for name in names:
            out[name] = _summary([_round(base, port, tid, [] if name == "none" else load, outage_of(name))
                                  for _ in range(rounds)])
            s = out[name]  # a long bench says how far it is (stderr: stdout stays the table or JSON)
            print(f"  {root.name} {name}: answer p99 {s['answer_p99_ms']:.1f} ms, last sample "
                  f"{_cell(s['last_sample_max_ms'])} ms, health p99 {_cell(s['health_p99_ms'])} ms, "
                  f"misses {s['deadline_misses']}", file=sys.stderr, flush=True)
        return out
    finally:
        kill(proc)


def _design(root: Path, tmp: Path, rounds: int, pg, label: str) -> dict:
    """Every scenario with the checkout `root`: SQLite ones on a file of `tmp`, the PostgreSQL
    one on a database of its own on the private cluster `pg` (a str: why there is none)."""
    db = tmp / f"estop-{label}.db"
    lite = [n for n in SCENARIOS if n != PG_SCENARIO]
    out = _scenarios(root, f"sqlite:///{db}", tmp, lite, rounds,
                     lambda name: _Locked(db) if name == "heavy+locked" else None)
    if isinstance(pg, str):
        out[PG_SCENARIO] = {"skipped": pg}
    else:
        url = pg.url(pg.create_database(f"estop_{label}"))
        out.update(_scenarios(root, url, tmp, [PG_SCENARIO], rounds, lambda name: _PostgresDown(pg)))
    return out


def _p99(xs: list[float | None]) -> float | None:
    xs = sorted(x for x in xs if x is not None and math.isfinite(x))
    return xs[min(len(xs) - 1, int(round(0.99 * (len(xs) - 1))))] if xs else None


def _max(xs: list[float | None]) -> float | None:
    """The largest; None when one is unknown (a live stream that saw no sample)."""
    return None if any(x is None for x in xs) or not xs else max(xs)


def _summary(rounds: list[dict]) -> dict:
    ans = [r["answer_ms"] for r in rounds]
    return {"estops": len(rounds), "answer_p50_ms": statistics.median(ans), "answer_p99_ms": _p99(ans),
            "last_sample_max_ms": _max([r["last_sample_ms"] for r in rounds]),
            "deadline_misses": sum(r["deadline_misses"] for r in rounds),
            "health_p99_ms": _p99([r["health_p99_ms"] for r in rounds]),
            "statuses": sorted({s for r in rounds for s in r["stopped"]}), "http": sorted({r["status"] for r in rounds})}


def _terminated(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def bench_estop_load(rounds: int = 20, baseline: str | None = None, baseline_rounds: int | None = None) -> dict:
    """Each scenario `rounds` times with this checkout, and `baseline_rounds` times (default:
    `rounds`) with `baseline` (a git revision of the old design, checked out in a temporary
    worktree) when given: the old design's e-stop under load takes up to a minute a round. The
    private PostgreSQL cluster lives for the whole bench and is removed on the way out, also on
    Ctrl-C or SIGTERM."""
    baseline_rounds = rounds if baseline_rounds is None else baseline_rounds
    if shutil.which("wrk") is None:
        return {"error": "wrk is not installed (apt-get install wrk)"}
    root = Path(__file__).resolve().parents[2]
    main = threading.current_thread() is threading.main_thread()
    old_term = signal.signal(signal.SIGTERM, _terminated) if main else None  # a SIGTERM runs the finally
    try:
        with tempfile.TemporaryDirectory() as tmp, contextlib.ExitStack() as stack:
            pg = private_pg.unavailable()  # a str: why the PostgreSQL scenario is skipped
            if pg is None:
                try:
                    pg = stack.enter_context(private_pg.PrivatePostgres())
                except RuntimeError as exc:  # initdb or pg_ctl refused: the other scenarios still run
                    pg = f"the private PostgreSQL cluster did not start: {exc}"
            out = {"rounds": rounds, "goals": GOALS, "this": _design(root, Path(tmp), rounds, pg, "this")}
            if baseline:
                old = Path(tmp) / "baseline"
                subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(old), baseline],
                               check=True, capture_output=True)
                try:
                    out["baseline"] = {"rev": baseline, "rounds": baseline_rounds,
                                       **_design(old, Path(tmp), baseline_rounds, pg, "baseline")}
                finally:
                    subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(old)],
                                   capture_output=True)
    finally:
        if main:
            signal.signal(signal.SIGTERM, old_term)
    return out


def _cell(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def format_estop_load(r: dict) -> str:
    if "error" in r:
        return f"estop-load: not measured ({r['error']})"
    g = r["goals"]
    per = f"{r['rounds']} e-stops per scenario" + (
        f" ({r['baseline']['rounds']} for the baseline)" if r.get("baseline", {}).get("rounds", r["rounds"]) != r["rounds"]
        else "")
    lines = [f"e-stop with 2 live real-time runs, {per}; goals: answer p99 <= "
             f"{g['answer_p99_ms']:.0f} ms, last sample <= {g['last_sample_ms']:.0f} ms after, /api/health p99 <= "
             f"{g['health_p99_ms']:.0f} ms, 0 deadline misses",
             f"{'design':<9} {'load':<13} {'answer p50':>10} {'p99 [ms]':>9} {'last sample':>12} {'health p99':>11} "
             f"{'misses':>7}  verdict"]
    for design in ("this", "baseline"):
        if design not in r:
            continue
        for name in SCENARIOS:
            s = r[design][name]
            if "skipped" in s:
                lines.append(f"{design:<9} {name:<13} skipped: {s['skipped']}")
                continue
            last, health = s["last_sample_max_ms"], s["health_p99_ms"]
            ok = (s["answer_p99_ms"] <= g["answer_p99_ms"] and last is not None and last <= g["last_sample_ms"]
                  and s["deadline_misses"] == 0
                  and (name == "none" or (health is not None and health <= g["health_p99_ms"])))
            lines.append(f"{design:<9} {name:<13} {s['answer_p50_ms']:>10.1f} {s['answer_p99_ms']:>9.1f} "
                         f"{_cell(last):>12} {_cell(health):>11} {s['deadline_misses']:>7}  {'PASS' if ok else 'MISS'}"
                         + ("" if s["http"] == [200] else f"  (HTTP {s['http']})"))
    if "baseline" in r:
        for name in SCENARIOS:
            if "skipped" in r["this"][name] or "skipped" in r["baseline"][name]:
                continue
            a, b = r["this"][name]["answer_p99_ms"], r["baseline"][name]["answer_p99_ms"]
            lines.append(f"answer p99 {name}: this / baseline ({r['baseline']['rev']}) = {a / b:.3g}")
    return "\n".join(lines)
