"""SIGTERM stops a real `rollrace serve` within 10 s whatever work is pending (issue 20): the
heavy pool full of PDF renders of a long run, more waiting for a place, and a live real-time run.

The 10 s is the issue's stated bound, so this test times it. Why it holds with a margin: the
server gives requests in flight `rollrace.cli.serve.SHUTDOWN_GRACE_S` (2 s) to finish, then
cancels them, terminates the heavy workers (whatever they render) and stops the run: 2.5 s
measured on a 2-core machine, leaving ~7 s for a slower or loaded one. The pending work is sized
from a measured render so that finishing it would take about three times the bound: a server
that waits for its work before it exits (uvicorn without a graceful time-out: 57 s here, on
the code before the fix) fails here.
"""

from __future__ import annotations

import math
import os
import signal
import sqlite3
import subprocess
import threading
import time

import httpx
import pytest
from support import wait_until

from rollrace.bench.process import free_port, kill, start_server

pytestmark = pytest.mark.realtime

TOKEN = "shutdown-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
BOUND_S = 10.0
WORKERS = 2


def _group_alive(pgid: int) -> bool:
    """Any process of the server's session left that is not a zombie (its workers, its runs)."""
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":  # fields after the name: state, ppid, pgrp
            return True
    return False


def test_sigterm_stops_the_server_within_10_s_with_heavy_work_pending(tmp_path):
    port = free_port()
    base = f"http://127.0.0.1:{port}"
    db = tmp_path / "shutdown.db"
    # A deep queue: the pending work is what this test chooses, not what the default admits.
    proc = start_server(f"sqlite:///{db}", port, TOKEN, env={"ROLLRACE_DATA_DIR": str(tmp_path),
                                                             "ROLLRACE_HEAVY_WORKERS": str(WORKERS),
                                                             "ROLLRACE_HEAVY_QUEUE": "300"})
    try:
        tid = httpx.get(f"{base}/api/tracks").json()[0]["id"]
        long = httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 20}, headers=AUTH).json()["id"]
        wait_until(lambda: httpx.get(f"{base}/api/runs/{long}").json()["status"] not in ("queued", "running"),
                   300, "the 20-lap run", step=0.2)
        pdf = f"{base}/api/runs/{long}/report.pdf"
        assert httpx.get(pdf, timeout=120).status_code == 200  # the workers started, warm
        t = time.perf_counter()
        assert httpx.get(pdf, timeout=120).content[:4] == b"%PDF"
        render_s = time.perf_counter() - t
        n = min(300, math.ceil(3 * BOUND_S * WORKERS / render_s) + WORKERS)
        live = httpx.post(f"{base}/api/runs", json={"track_id": tid, "laps": 50, "realtime": True},
                          headers=AUTH).json()["id"]
        wait_until(lambda: httpx.get(f"{base}/api/runs/{live}").json()["status"] == "running", 60, "the live run",
                   step=0.1)

        answers: list[tuple[float, object]] = []

        def render() -> None:
            try:
                code: object = httpx.get(pdf, timeout=120).status_code
            except httpx.HTTPError as exc:  # the server went away with the request in flight
                code = type(exc).__name__
            answers.append((time.monotonic(), code))

        clients = [threading.Thread(target=render, daemon=True) for _ in range(n)]
        for c in clients:
            c.start()
        time.sleep(1.0)  # every request sent and admitted (or refused)
        refused = sum(1 for _, code in answers if code != 200)
        pending = n - len(answers)
        pending_work_s = pending * render_s / WORKERS  # at best both workers busy all along
        assert refused == 0, f"{refused} of {n} renders were refused: the queue was meant to take them all"
        assert pending_work_s > 2 * BOUND_S, (
            f"only {pending} renders ({pending_work_s:.1f} s of work) pending: this test could not fail")

        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"the server still runs 60 s after SIGTERM, {pending} renders "
                                 f"(~{pending_work_s:.0f} s of work) pending") from None
        elapsed = time.monotonic() - t0
        done_after = sum(1 for at, code in answers if at >= t0 and code == 200)
        assert elapsed <= BOUND_S, (
            f"the server stopped {elapsed:.1f} s after SIGTERM (bound {BOUND_S:.0f} s; ~2.5 s expected: 2 s "
            f"grace, then the workers terminated) with {pending} renders pending (~{pending_work_s:.0f} s of work on "
            f"{WORKERS} workers, {done_after} finished after the signal)")
        print(f"\nSIGTERM to exit: {elapsed:.2f} s with {pending} PDF renders pending (~{pending_work_s:.0f} s of "
              f"work; one render {render_s:.2f} s), {done_after} finished after the signal; bound {BOUND_S:.0f} s")
        assert done_after < pending  # the pending work was cut short, not waited for
        wait_until(lambda: not _group_alive(proc.pid), 5, "the server's workers and run processes to be gone",
                   step=0.1)
        with sqlite3.connect(db) as conn:  # the live run's robot was stopped, and the record says why
            status, error = conn.execute("SELECT status, error FROM runs WHERE id = ?", (live,)).fetchone()
        assert status == "stopped" and "server shut down" in (error or ""), (status, error)
    finally:
        kill(proc)
