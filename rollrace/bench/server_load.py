"""The dashboard's API under load, measured by a C load generator (Debian's `wrk`), while a run
is live: requests/s and latency percentiles of the hot reads, with the read cache on (the
default) and off (ROLLRACE_READ_CACHE_MAX_AGE_S=0, every read a query) in the same run.

A Python client on the same 2 cores measures itself, not the server; wrk drives 50 connections
from one thread in C. Without wrk the benchmark says so and measures nothing.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time

import httpx

from rollrace.bench.process import free_port, kill, start_server

TOKEN = "bench-load-token"
GOAL_RPS, GOAL_P99_MS = 1500.0, 50.0  # issue 14: the laps and runs reads
_UNIT_MS = {"us": 1e-3, "ms": 1.0, "s": 1e3}


def _ms(text: str) -> float:
    m = re.fullmatch(r"([\d.]+)(us|ms|s)", text.strip())
    return float(m.group(1)) * _UNIT_MS[m.group(2)] if m else float("nan")


def wrk(url: str, connections: int = 50, seconds: float = 5.0) -> dict:
    """One wrk run: requests/s, p50/p90/p99 latency [ms], non-2xx responses and socket errors."""
    out = subprocess.run(["wrk", "-t1", f"-c{connections}", f"-d{seconds:g}s", "--latency", url],
                         capture_output=True, text=True, timeout=seconds + 30).stdout
    pct = dict(re.findall(r"^\s+(50|90|99)%\s+(\S+)", out, re.M))
    rps = re.search(r"Requests/sec:\s+([\d.]+)", out)
    bad = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    errors = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", out)
    return {"rps": float(rps.group(1)) if rps else 0.0, "p50_ms": _ms(pct.get("50", "")),
            "p90_ms": _ms(pct.get("90", "")), "p99_ms": _ms(pct.get("99", "")),
            "non_2xx": int(bad.group(1)) if bad else 0, "socket_errors": sum(map(int, errors.groups())) if errors else 0}


def _one_server(tmp: str, cache_age_s: float, connections: int, seconds: float) -> dict:
    port = free_port()
    base, auth = f"http://127.0.0.1:{port}", {"Authorization": f"Bearer {TOKEN}"}
    proc = start_server(f"sqlite:///{tmp}/load_{cache_age_s:g}.db", port, TOKEN,
                        env={"ROLLRACE_READ_CACHE_MAX_AGE_S": str(cache_age_s)})
    try:
        tid = httpx.get(f"{base}/api/tracks").json()[0]["id"]
        done = httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 3}, headers=auth, timeout=60).json()["id"]
        while httpx.get(f"{base}/api/runs/{done}").json()["status"] in ("queued", "running"):
            time.sleep(0.2)
        live = httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 50, "realtime": True},
                          headers=auth, timeout=60).json()["id"]
        # Measured once it drives: its process start (imports, the MPC's first solve) is not a
        # live run's steady load.
        t0 = time.monotonic()
        while ((httpx.get(f"{base}/api/runs/{live}").json().get("live") or {}).get("sim_time_s", 0.0) < 2.0
               and time.monotonic() - t0 < 60):
            time.sleep(0.1)
        paths = {"health": "/api/health", "runs": "/api/runs", "laps": f"/api/runs/{done}/laps",
                 "samples_lap": f"/api/runs/{done}/samples?lap=1", "live_laps": f"/api/runs/{live}/laps"}
        out = {name: wrk(base + path, connections, seconds) for name, path in paths.items()}
        out["live_status"] = httpx.get(f"{base}/api/runs/{live}").json()["status"]
        httpx.post(f"{base}/api/runs/{live}/stop", headers=auth, timeout=30)
        return out
    finally:
        kill(proc)


def bench_server_load(connections: int = 50, seconds: float = 5.0) -> dict:
    if shutil.which("wrk") is None:
        return {"error": "wrk is not installed (apt-get install wrk): a Python client on these cores would "
                         "measure itself"}
    with tempfile.TemporaryDirectory() as tmp:
        cached = _one_server(tmp, 2.0, connections, seconds)
        uncached = _one_server(tmp, 0.0, connections, seconds)
    ratios = {k: cached[k]["rps"] / uncached[k]["rps"] for k in cached if isinstance(cached[k], dict)
              and uncached[k]["rps"] > 0}
    goal = all(cached[k]["rps"] >= GOAL_RPS and cached[k]["p99_ms"] <= GOAL_P99_MS for k in ("runs", "laps"))
    return {"connections": connections, "seconds": seconds, "cache_on": cached, "cache_off": uncached,
            "rps_on_vs_off": ratios, "goal": {"rps": GOAL_RPS, "p99_ms": GOAL_P99_MS, "met": goal}}


def format_server_load(r: dict) -> str:
    if "error" in r:
        return f"server load: not measured ({r['error']})"
    lines = [f"wrk, {r['connections']} connections, {r['seconds']:g} s per URL, a realtime run driving "
             f"(its status during the load: {r['cache_on']['live_status']})",
             f"{'URL':<12} {'cache on req/s':>15} {'p50':>7} {'p99 [ms]':>9} {'cache off req/s':>16} {'p99 [ms]':>9} "
             f"{'on/off':>7}"]
    for k, on in r["cache_on"].items():
        if not isinstance(on, dict):
            continue
        off = r["cache_off"][k]
        lines.append(f"{k:<12} {on['rps']:>15.0f} {on['p50_ms']:>7.1f} {on['p99_ms']:>9.1f} {off['rps']:>16.0f} "
                     f"{off['p99_ms']:>9.1f} {r['rps_on_vs_off'].get(k, float('nan')):>6.2f}x"
                     + (f"  ({on['non_2xx']} non-2xx)" if on["non_2xx"] else ""))
    g = r["goal"]
    lines.append(f"goal (runs and laps reads, cache on): >= {g['rps']:.0f} req/s and p99 <= {g['p99_ms']:.0f} ms: "
                 f"{'PASS' if g['met'] else 'MISS'}")
    return "\n".join(lines)
