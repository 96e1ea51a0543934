"""A `rollrace serve` child process on a free loopback port, or an app served in a thread (benchmarks, tests)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(db_url: str, port: int, token: str, timeout_s: float = 60.0,
                 env: dict[str, str] | None = None, root: Path | None = None) -> subprocess.Popen:
    """Start the server in its own process group and wait until /api/health answers.

    env: more environment for the server (e.g. ROLLRACE_EXECUTOR), on top of this process's.
    root: another checkout's code instead of this one's (a benchmark's baseline), on PYTHONPATH."""
    env = dict(os.environ, **(env or {}), DATABASE_URL=db_url, ROLLRACE_OPERATOR_TOKEN=token)
    if root is None:
        cmd, cwd = [str(Path(sys.executable).with_name("rollrace"))], ROOT
    else:
        cmd, cwd, env["PYTHONPATH"] = [sys.executable, "-m", "rollrace"], root, str(root)
    proc = subprocess.Popen([*cmd, "serve", "--port", str(port)], cwd=cwd, env=env,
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


@contextmanager
def serve_in_thread(app, name: str = "rollrace-server", timeout_s: float = 60.0):
    """Run an ASGI app on uvicorn (127.0.0.1, a free port) in a thread; yields "127.0.0.1:port"."""
    import uvicorn

    port = free_port()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, name=name, daemon=True)
    thread.start()
    deadline = time.monotonic() + timeout_s
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError(f"{name} did not start")
        time.sleep(0.05)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        server.should_exit = True
        thread.join(15)
