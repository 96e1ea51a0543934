"""The e-stop under load, through a real server (`rollrace serve` on SQLite): two live real-time
runs, then `POST /api/estop`, with
  * no load;
  * "heavy": 40 concurrent anonymous heavy reads (run reports as PDF and HTML, a comparison, a
    delivery identification; four `wrk` processes of 10 connections) for the whole round;
  * "heavy+locked": the same with another process holding the SQLite write lock.
Per e-stop: how long the answer took, how long after it was sent each run's last stored sample
was (`last_sample_ms`: its sample time mapped to the wall clock by the live stream, whose samples
arrive no earlier than they were made: the smallest arrival - t is the offset, within a few ms),
the runs' MPC deadline misses before the stop, and `/api/health` p99 during the load (wrk).

`baseline`: a checkout of the old design (the e-stop a sync route on the thread pool, behind the
token, waiting up to 1 s for the records) is measured the same way in the same run: the ratios
compare the two. PostgreSQL stopped is not a scenario here: it would stop the machine's server
for everything else that uses it (`tests/test_db_outage.py` stops it inside a test).
"""

from __future__ import annotations

import json
import math
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

from rollrace.bench.server_load import wrk
from server.process import free_port, kill, start_server

TOKEN = "bench-estop-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
GOALS = {"answer_p99_ms": 100.0, "last_sample_ms": 50.0, "health_p99_ms": 100.0, "deadline_misses": 0}
SCENARIOS = ("none", "heavy", "heavy+locked")
LOCKER = ("import sqlite3, sys, time\nc = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
          "c.execute('BEGIN IMMEDIATE'); c.execute('UPDATE tracks SET name = name')\n"
          "print('locked', flush=True); time.sleep(float(sys.argv[2])); c.execute('ROLLBACK')\n")


def _wait(base: str, rid: int, done, timeout: float = 120.0) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        run = httpx.get(f"{base}/api/runs/{rid}", timeout=30).json()
        if done(run):
            return run
        time.sleep(0.1)
    raise RuntimeError(f"run {rid}: {run['status']} after {timeout:.0f} s")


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


def _round(base: str, port: int, db: Path, tid: int, load: list[str], locked: bool) -> dict:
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
    locker = (subprocess.Popen([sys.executable, "-c", LOCKER, str(db), "6"], stdout=subprocess.PIPE, text=True)
              if locked else None)
    if locker is not None:
        locker.stdout.readline()
    with httpx.Client(timeout=60) as client:  # made before: building one (its TLS context) costs ~15 ms
        client.get(f"{base}/api/health")  # and connected
        sent = time.time()
        t0 = time.perf_counter()
        answer = client.post(f"{base}/api/estop", headers=AUTH)
        answer_ms = (time.perf_counter() - t0) * 1e3
    for p in loaders:
        p.wait(30)
    if load:
        prober.join(30)
    if locker is not None:
        locker.wait(30)
    ends = [_wait(base, r, lambda x: x["status"] not in ("queued", "running")) for r in runs]
    last_ms, misses = [], 0
    for r, s, run in zip(runs, streams, ends):
        t_last = httpx.get(f"{base}/api/runs/{r}/samples", timeout=60).json()["t"][-1]
        last_ms.append((s.offset + t_last - sent) * 1e3 if math.isfinite(s.offset) else None)
        misses += int((run.get("summary") or {}).get("deadline_misses", 0))
    return {"answer_ms": answer_ms, "status": answer.status_code, "last_sample_ms": _max(last_ms),
            "deadline_misses": misses, "stopped": [e["status"] for e in ends],
            # wrk prints a zero latency when no request came back at all: that is no answer, not 0 ms
            "health_p99_ms": health.get("p99_ms") if health.get("rps", 0.0) > 0 else None}


def _design(root: Path, tmp: Path, rounds: int) -> dict:
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    db = tmp / f"estop-{port}.db"
    proc = start_server(f"sqlite:///{db}", port, TOKEN, env={"ROLLRACE_DATA_DIR": str(db.parent)}, root=root)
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
        for name in SCENARIOS:
            got = [_round(base, port, db, tid, [] if name == "none" else load, name.endswith("locked"))
                   for _ in range(rounds)]
            out[name] = _summary(got)
        return out
    finally:
        kill(proc)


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


def bench_estop_load(rounds: int = 20, baseline: str | None = None) -> dict:
    """Each scenario `rounds` times with this checkout, and with `baseline` (a git revision of the
    old design, checked out in a temporary worktree) when given."""
    if shutil.which("wrk") is None:
        return {"error": "wrk is not installed (apt-get install wrk)"}
    root = Path(__file__).resolve().parents[2]
    with tempfile.TemporaryDirectory() as tmp:
        out = {"rounds": rounds, "goals": GOALS, "this": _design(root, Path(tmp), rounds)}
        if baseline:
            old = Path(tmp) / "baseline"
            subprocess.run(["git", "-C", str(root), "worktree", "add", "--detach", str(old), baseline], check=True,
                           capture_output=True)
            try:
                out["baseline"] = {"rev": baseline, **_design(old, Path(tmp), rounds)}
            finally:
                subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(old)], capture_output=True)
    return out


def _cell(x: float | None) -> str:
    return "-" if x is None else f"{x:.1f}"


def format_estop_load(r: dict) -> str:
    if "error" in r:
        return f"estop-load: not measured ({r['error']})"
    g = r["goals"]
    lines = [f"e-stop with 2 live real-time runs, {r['rounds']} e-stops per scenario; goals: answer p99 <= "
             f"{g['answer_p99_ms']:.0f} ms, last sample <= {g['last_sample_ms']:.0f} ms after, /api/health p99 <= "
             f"{g['health_p99_ms']:.0f} ms, 0 deadline misses",
             f"{'design':<9} {'load':<13} {'answer p50':>10} {'p99 [ms]':>9} {'last sample':>12} {'health p99':>11} "
             f"{'misses':>7}  verdict"]
    for design in ("this", "baseline"):
        if design not in r:
            continue
        for name in SCENARIOS:
            s = r[design][name]
            last, health = s["last_sample_max_ms"], s["health_p99_ms"]
            ok = (s["answer_p99_ms"] <= g["answer_p99_ms"] and last is not None and last <= g["last_sample_ms"]
                  and s["deadline_misses"] == 0
                  and (name == "none" or (health is not None and health <= g["health_p99_ms"])))
            lines.append(f"{design:<9} {name:<13} {s['answer_p50_ms']:>10.1f} {s['answer_p99_ms']:>9.1f} "
                         f"{_cell(last):>12} {_cell(health):>11} {s['deadline_misses']:>7}  {'PASS' if ok else 'MISS'}"
                         + ("" if s["http"] == [200] else f"  (HTTP {s['http']})"))
    if "baseline" in r:
        for name in SCENARIOS:
            a, b = r["this"][name]["answer_p99_ms"], r["baseline"][name]["answer_p99_ms"]
            lines.append(f"answer p99 {name}: this / baseline ({r['baseline']['rev']}) = {a / b:.3f}")
    return "\n".join(lines)
