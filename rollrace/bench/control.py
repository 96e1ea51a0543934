"""`bench_control()`: the control loop's timing in a server under load, per executor.

Issue 10's benchmark. For each executor in the same run, "thread" (the old in-process
design: the run on a thread of the server's process, sharing its GIL) and "local" (a process
per run, the product's default), a fresh server (`rollrace serve` as users run it, a child
process on a free loopback port, a temporary SQLite database with the L-track and its
raceline, `ROLLRACE_EXECUTOR` set) gets:

* one headless Chromium page (Debian's, Playwright) on the live view `/viser/`;
* a real-time MuJoCo run, 1 lap, roll ON (POST /api/runs with the operator token);
* while it drives, Debian's `wrk` (C, 50 connections, one thread) reads GET /api/runs/<id>.

Then the run's stored summary gives the MPC solve times (median, p99), its deadline misses
and the loop's timing (`controller.loop`: tick lateness p99); wrk gives the API's p99
latency and requests/s. Printed: one row per executor, the ratios local/thread, and the
goals (zero deadline misses, lateness p99 <= 2 ms, solve p99 <= 5 ms) for each.

    rollrace bench control [--connections 50] [--json]

Without wrk the runs are measured without load (and said so); without Chromium, without a
browser. The server child runs in its own process group: at the end it gets SIGTERM (a
clean shutdown, which stops and reaps its run process), then its whole group SIGKILL.
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]
L_TRACK = ROOT / "tracks" / "l_track.json"
EXECUTORS = ("thread", "local")  # the old in-process design first, then a process per run
GOAL_MISSES = 0
GOAL_LATENESS_P99_MS = 2.0
GOAL_SOLVE_P99_MS = 5.0
TERMINAL = ("completed", "stopped", "aborted", "failed")
_UNIT_MS = {"us": 1e-3, "ms": 1.0, "s": 1e3, "m": 60e3, "h": 3600e3}


def parse_wrk(text: str) -> dict:
    """wrk's --latency report: {"p50_ms", "p75_ms", "p90_ms", "p99_ms", "requests",
    "requests_per_s", "errors"} (errors: socket errors plus non-2xx/3xx answers)."""
    out: dict = {}
    dist = text.split("Latency Distribution", 1)[-1]
    for pct, value, unit in re.findall(r"^\s*(50|75|90|99)(?:\.0+)?%\s+([\d.]+)(us|ms|s|m|h)\b", dist, re.M):
        out[f"p{pct}_ms"] = float(value) * _UNIT_MS[unit]
    m = re.search(r"Requests/sec:\s+([\d.]+)", text)
    out["requests_per_s"] = float(m.group(1)) if m else None
    m = re.search(r"^\s*(\d+) requests in", text, re.M)
    out["requests"] = int(m.group(1)) if m else None
    errors = 0
    m = re.search(r"Socket errors: connect (\d+), read (\d+), write (\d+), timeout (\d+)", text)
    if m:
        errors += sum(int(g) for g in m.groups())
    m = re.search(r"Non-2xx or 3xx responses: (\d+)", text)
    if m:
        errors += int(m.group(1))
    out["errors"] = errors
    return out


def _seed(db_url: str) -> tuple[int, float]:
    """The L-track and its raceline (the cached one) in a new database: (track id, lap time)."""
    from controller.params import Params
    from controller.raceline.cache import cached_raceline
    from controller.raceline.files import raceline_to_dict
    from controller.track.geometry import load_track
    from server.db.store import Store
    from server.services.racelines import track_key

    trk = load_track(L_TRACK)
    rl = cached_raceline(trk, Params(), cache_dir=ROOT / "data" / "racelines")
    store = Store(db_url)
    try:
        data = json.loads(L_TRACK.read_text())
        track = store.create_track(data.pop("name", "L-track"), data)
        store.save_raceline(track["id"], {**raceline_to_dict(rl), "track_key": track_key(trk)}, float(rl.lap_time_s))
    finally:
        store.close()
    return track["id"], float(rl.lap_time_s)


def _stop_server(proc: subprocess.Popen) -> None:
    """SIGTERM (clean shutdown: the run manager stops and reaps its run process), then SIGKILL
    to the whole process group, so nothing it started outlives the bench."""
    from rollrace.bench.process import kill

    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(15)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            pass
    kill(proc)


class _Frames:
    """WebSocket frames one page receives on the live view (counted, not decoded: the bench's
    own work stays small)."""

    def __init__(self, page, path: str = "/viser"):
        self.path, self.frames = path, 0
        page.on("websocket", self._on_websocket)

    def _on_websocket(self, ws) -> None:
        from urllib.parse import urlsplit

        if urlsplit(ws.url).path.rstrip("/") == self.path:
            ws.on("framereceived", self._on_frame)

    def _on_frame(self, _payload) -> None:
        self.frames += 1


def _pause(page, seconds: float) -> None:
    """Wait; with a page open, inside Playwright (it delivers the page's events meanwhile)."""
    if page is not None:
        page.wait_for_timeout(seconds * 1000)
    else:
        time.sleep(seconds)


def _client_cmd(nice: int) -> list[str]:
    """How the load generator and the browser are started: at a lower priority (`nice`), and
    unable to raise it again (no CAP_SYS_NICE: Chromium run as root gives its compositor
    threads nice -8 otherwise). They stand for remote clients: on a real deployment neither
    takes CPU from the server's host. []: as they are."""
    if nice <= 0:
        return []
    cmd = []
    setpriv = shutil.which("setpriv")
    if setpriv and os.geteuid() == 0:
        cmd = [setpriv, "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]
    return cmd + [shutil.which("nice") or "nice", "-n", str(int(nice))]


def _chromium_wrapper(folder: str, chromium: str, nice: int) -> str:
    """An executable that starts Chromium through `_client_cmd(nice)` (Playwright's
    executable_path); Chromium itself where there is nothing to wrap."""
    cmd = _client_cmd(nice)
    if not cmd:
        return chromium
    path = Path(folder) / "chromium"
    path.write_text("#!/bin/sh\nexec " + " ".join(cmd + [chromium]) + ' "$@"\n')
    path.chmod(0o755)
    return str(path)


def _one(executor: str, browser, wrk: str | None, connections: int, target: str, load_s: float | None,
         client_nice: int = 10) -> dict:
    from rollrace.bench.process import free_port, start_server

    with tempfile.TemporaryDirectory(prefix=f"rollrace-bench-control-{executor}-") as tmp:
        db_url = f"sqlite:///{tmp}/bench.db"
        track_id, lap_time_s = _seed(db_url)
        token = secrets.token_urlsafe(12)
        port = free_port()
        env = {"ROLLRACE_EXECUTOR": executor, "ROLLRACE_DATA_DIR": f"{tmp}/data",
               "ROLLRACE_VISER_PORT": str(free_port()), "ROLLRACE_MAX_CONCURRENT_RUNS": "1"}
        t_start = time.monotonic()
        proc = start_server(db_url, port, token, timeout_s=60.0, env=env)
        base = f"http://127.0.0.1:{port}"
        api = httpx.Client(base_url=base, timeout=30, headers={"Authorization": f"Bearer {token}"})
        context = page = frames = None
        run_id = None
        out: dict = {"executor": executor}
        try:
            out["server_start_s"] = round(time.monotonic() - t_start, 2)
            t_page = time.monotonic()
            if browser is not None:
                context = browser.new_context(viewport={"width": 1280, "height": 800})
                page = context.new_page()
                frames = _Frames(page)
                page.goto(f"{base}/viser/", wait_until="load", timeout=60_000)
                t0 = time.monotonic()
                while frames.frames < 1 and time.monotonic() - t0 < 15:  # the scene arrived
                    _pause(page, 0.05)
                _pause(page, 0.5)  # past the first render
            out["page_s"] = round(time.monotonic() - t_page, 2)
            r = api.post("/api/runs", json={"track_id": track_id, "plant": "mujoco", "roll": True, "laps": 1,
                                            "realtime": True})
            r.raise_for_status()
            run_id = r.json()["id"]
            out["run_id"] = run_id
            # The standing wait: the run process is built (spawn, MuJoCo, MPC) and drives.
            t0 = time.monotonic()
            while True:
                run = api.get(f"/api/runs/{run_id}").json()
                live = run.get("live") or {}
                if live.get("phase") == "driving" and live.get("sim_time_s", 0) > 0:
                    break
                if run["status"] in TERMINAL:
                    raise RuntimeError(f"run {run_id} ended before driving: {run['status']} {run.get('error')}")
                if time.monotonic() - t0 > 90:
                    raise RuntimeError(f"run {run_id} did not start driving within 90 s")
                _pause(page, 0.05)
            out["run_start_s"] = round(time.monotonic() - t0, 2)
            sim0 = live["sim_time_s"]
            f0, t_load = (frames.frames if frames else 0), time.monotonic()
            url = f"{base}{target.format(run_id=run_id)}"
            duration = int(load_s) if load_s else max(2, math.ceil(lap_time_s - sim0))
            if wrk:
                w = subprocess.Popen([*_client_cmd(client_nice), wrk, "-t1", f"-c{connections}", f"-d{duration}s", "--latency", url],
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     start_new_session=True)
                try:
                    while w.poll() is None:
                        if time.monotonic() - t_load > duration + 20:
                            raise RuntimeError("wrk did not end")
                        _pause(page, 0.1)
                finally:
                    if w.poll() is None:
                        os.killpg(w.pid, signal.SIGKILL)
                    text = w.communicate(timeout=10)[0]
                out["wrk"] = parse_wrk(text) | {"connections": connections, "duration_s": duration, "url": target}
                if out["wrk"].get("p99_ms") is None:
                    out["wrk"]["raw"] = text[-2000:]
            load_window = time.monotonic() - t_load
            sim1 = (api.get(f"/api/runs/{run_id}").json().get("live") or {}).get("sim_time_s")
            t0 = time.monotonic()
            while (run := api.get(f"/api/runs/{run_id}").json())["status"] not in TERMINAL:
                if time.monotonic() - t0 > 60:
                    raise RuntimeError(f"run {run_id} did not end within 60 s after the load")
                _pause(page, 0.1)
            run_window = time.monotonic() - t_load
            if frames is not None:
                out["browser_frames_per_s"] = round((frames.frames - f0) / max(run_window, 1e-9), 1)
            s = run.get("summary") or {}
            timing = s.get("timing") or {}
            solve = s.get("mpc_solve_ms") or {}
            out.update(status=run["status"], error=run.get("error"), sim_time_s=s.get("sim_time_s"),
                       solve_median_ms=solve.get("median"), solve_p99_ms=solve.get("p99"),
                       solve_max_ms=solve.get("max"),
                       deadline_misses=timing.get("deadline_misses", s.get("deadline_misses")),
                       lateness_p99_ms=(timing.get("lateness_ms") or {}).get("p99"),
                       lateness_max_ms=(timing.get("lateness_ms") or {}).get("max"),
                       plan_age_p99_ms=(timing.get("plan_age_ms") or {}).get("p99"),
                       live_dropped=s.get("live_dropped"), timing_in_summary=bool(timing),
                       load_window_s=round(load_window, 2),
                       load_sim_s=round(sim1 - sim0, 2) if wrk and sim1 is not None else None,
                       run_after_load_s=round(run_window - load_window, 2), total_s=round(time.monotonic() - t_start, 2))
            return out
        finally:
            if run_id is not None:
                try:
                    if api.get(f"/api/runs/{run_id}").json()["status"] not in TERMINAL:
                        api.post(f"/api/runs/{run_id}/stop")
                except httpx.HTTPError:
                    pass
            if context is not None:
                context.close()
            api.close()
            _stop_server(proc)


def _ratio(a, b):
    return round(a / b, 3) if isinstance(a, (int, float)) and isinstance(b, (int, float)) and b else None


def _goals(row: dict) -> dict:
    def ok(v, limit):
        return v is not None and v <= limit

    g = {"misses": ok(row.get("deadline_misses"), GOAL_MISSES),
         "lateness": ok(row.get("lateness_p99_ms"), GOAL_LATENESS_P99_MS),
         "solve": ok(row.get("solve_p99_ms"), GOAL_SOLVE_P99_MS)}
    g["all"] = all(g.values()) and row.get("status") == "completed"
    return g


def bench_control(connections: int = 50, target: str = "/api/runs/{run_id}", load_s: float | None = None,
                  executors=EXECUTORS, browser: bool = True, client_nice: int = 10) -> dict:
    """For each executor, in this one run: a real-time MuJoCo lap in a fresh server while wrk
    (`connections`) reads `target` and one browser shows the live view.

    client_nice: wrk and Chromium run at this nice value (0: as they are; see `_client_cmd`)."""
    wrk = shutil.which("wrk")
    result: dict = {"connections": connections, "target": target, "wrk": wrk, "client_nice": client_nice,
                    "cores": os.cpu_count(), "notes": [],
                    "goals": {"deadline_misses": GOAL_MISSES, "lateness_p99_ms": GOAL_LATENESS_P99_MS,
                              "solve_p99_ms": GOAL_SOLVE_P99_MS}, "rows": {}}
    if not wrk:
        result["notes"].append("wrk not found (apt-get install wrk): measured without API load")
    chromium = "/usr/bin/chromium"
    t0 = time.monotonic()
    pw_cm = None
    b = None
    wrap_dir = tempfile.TemporaryDirectory(prefix="rollrace-bench-control-")
    try:
        if browser and os.path.exists(chromium):
            try:
                from playwright.sync_api import sync_playwright

                from rollrace.bench.live import CHROMIUM_ARGS

                pw_cm = sync_playwright()
                pw = pw_cm.__enter__()
                b = pw.chromium.launch(executable_path=_chromium_wrapper(wrap_dir.name, chromium, client_nice),
                                       args=CHROMIUM_ARGS)
            except Exception as exc:  # noqa: BLE001 - measured without the browser, and said so
                result["notes"].append(f"no browser ({type(exc).__name__}: {exc})")
                b = None
        elif browser:
            result["notes"].append(f"no Chromium at {chromium}: measured without a browser")
        for name in executors:
            try:
                result["rows"][name] = _one(name, b, wrk, connections, target, load_s, client_nice)
            except Exception as exc:  # noqa: BLE001 - the other executor still counts
                result["rows"][name] = {"executor": name, "bench_error": f"{type(exc).__name__}: {exc}"}
    finally:
        if b is not None:
            b.close()
        if pw_cm is not None:
            pw_cm.__exit__(None, None, None)
        wrap_dir.cleanup()
    rows = result["rows"]
    for row in rows.values():
        if "bench_error" not in row:
            row["goals"] = _goals(row)
    old, new = rows.get("thread", {}), rows.get("local", {})
    keys = ("solve_median_ms", "solve_p99_ms", "deadline_misses", "lateness_p99_ms")
    result["local_vs_thread"] = {k: _ratio(new.get(k), old.get(k)) for k in keys}
    result["local_vs_thread"]["api_p99_ms"] = _ratio((new.get("wrk") or {}).get("p99_ms"),
                                                     (old.get("wrk") or {}).get("p99_ms"))
    result["local_vs_thread"]["requests_per_s"] = _ratio((new.get("wrk") or {}).get("requests_per_s"),
                                                         (old.get("wrk") or {}).get("requests_per_s"))
    result["goal_met"] = bool(new.get("goals", {}).get("all"))
    result["wall_s"] = round(time.monotonic() - t0, 1)
    return result


def _f(v, fmt: str = "{:.2f}") -> str:
    return "-" if v is None else fmt.format(v)


def format_control(r: dict) -> str:
    head = ["executor", "solve median", "solve p99", "misses", "lateness p99", "API p99", "req/s", "browser", "goals"]
    table = [head]
    for name, row in r["rows"].items():
        if "bench_error" in row:
            table.append([name, f"not measured: {row['bench_error']}"] + [""] * (len(head) - 2))
            continue
        w = row.get("wrk") or {}
        g = row["goals"]
        verdict = "PASS" if g["all"] else "FAIL (" + ", ".join(k for k in ("misses", "lateness", "solve")
                                                              if not g[k]) + (
            f"; run {row['status']}" if row["status"] != "completed" else "") + ")"
        table.append([f"{name} ({'in-process' if name == 'thread' else 'process per run'})",
                      _f(row["solve_median_ms"], "{:.2f} ms"), _f(row["solve_p99_ms"], "{:.2f} ms"),
                      _f(row["deadline_misses"], "{}"), _f(row["lateness_p99_ms"], "{:.2f} ms"),
                      _f(w.get("p99_ms"), "{:.1f} ms"), _f(w.get("requests_per_s"), "{:.0f}"),
                      _f(row.get("browser_frames_per_s"), "{:.0f} fr/s"), verdict])
    widths = [max(len(str(row[i])) for row in table if len(row) > i) for i in range(len(head))]
    lines = [" | ".join(str(c).ljust(widths[i]) for i, c in enumerate(row)).rstrip() for row in table]
    lines.insert(1, "-+-".join("-" * w for w in widths))
    q = r["local_vs_thread"]
    lines.append("local/thread: " + ", ".join(f"{k} x{v:.3f}" if v is not None else f"{k} -" for k, v in q.items()))
    g = r["goals"]
    lines.append(f"goals (local): deadline misses = {g['deadline_misses']}, lateness p99 <= {g['lateness_p99_ms']:.0f} ms, "
                 f"solve p99 <= {g['solve_p99_ms']:.0f} ms: {'PASS' if r['goal_met'] else 'FAIL'}")
    rows = [row for row in r["rows"].values() if "bench_error" not in row]
    if rows:
        w = rows[0].get("wrk") or {}
        load = (f"wrk -t1 -c{r['connections']} -d{w.get('duration_s')}s on GET {r['target']}" if w
                else "no API load")
        nice = f" at nice {r['client_nice']}" if r.get("client_nice") else ""
        page = "one Chromium page on /viser/" if rows[0].get("browser_frames_per_s") is not None else "no browser"
        lines.append(f"load: {load}; {page}; clients{nice}; realtime MuJoCo run, 1 lap, roll ON; "
                     f"{r.get('cores')} cores; bench {r['wall_s']:.0f} s")
    for n in r["notes"]:
        lines.append(f"note: {n}")
    return "\n".join(lines)
