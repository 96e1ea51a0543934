"""A `rollrace serve` child process on a free loopback port (benchmarks, end-to-end tests)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(db_url: str, port: int, token: str, timeout_s: float = 60.0) -> subprocess.Popen:
    """Start the server in its own process group and wait until /api/health answers."""
    exe = Path(sys.executable).with_name("rollrace")
    env = dict(os.environ, DATABASE_URL=db_url, ROLLRACE_OPERATOR_TOKEN=token)
    proc = subprocess.Popen([str(exe), "serve", "--port", str(port)], cwd=ROOT, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if proc.poll() is not None:
            raise RuntimeError(f"server exited with code {proc.returncode}")
        try:
            if httpx.get(f"http://127.0.0.1:{port}/api/health", timeout=1).status_code == 200:
                return proc
        except httpx.HTTPError:
            time.sleep(0.2)
    kill(proc)
    raise RuntimeError(f"server did not answer on port {port} within {timeout_s:.0f} s")


def kill(proc: subprocess.Popen) -> None:
    """SIGKILL the server and everything it started (no clean shutdown: as a crash)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(10)
