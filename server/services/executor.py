"""Where runs execute: an `Executor` starts a `RunSpec` and hands back a `RunHandle`.

The run manager only talks to handles (stop, estop, messages, liveness), so it does not care
where a run executes. `LocalProcessExecutor` runs each one in its own OS process on this host
(multiprocessing, "spawn": the server has threads, so it never forks); `RayExecutor`
(`executor_ray.py`, imported only when chosen) runs each as a Ray actor on a cluster.
`ThreadExecutor` is the old in-process design (the run on a thread of the server's own
process, sharing its GIL): the baseline of `rollrace bench control`, and handy for debugging
(a debugger or profiler sees the run).
`make_executor(name)` picks one by the setting's name (`ROLLRACE_EXECUTOR=local|thread|ray`).

A handle's messages are `controller.run_process.run`'s, read from a one-way pipe whose write end
only the run process holds: when the process ends (or dies), reading drains what it sent and
then raises EOFError, so a death is seen at once.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
import traceback
from collections import deque
from typing import Any, Protocol

from controller.run_process import RunSpec, process_main, run_process
from server.settings import Settings

EXECUTORS = ("local", "thread", "ray")


class RunHandle(Protocol):
    run_id: int

    def stop(self) -> None: ...  # the loop ends at its next tick; the plant gets end_run
    def estop(self) -> None: ...  # the same, flagged as an e-stop; never blocks
    def is_alive(self) -> bool: ...
    @property
    def exitcode(self) -> int | None: ...
    def kill(self) -> None: ...
    def join(self, timeout: float | None = None) -> bool: ...
    def recv(self, timeout: float) -> dict[str, Any] | None: ...  # None: nothing yet; EOFError: ended
    def close(self) -> None: ...


class Executor(Protocol):
    def start(self, spec: RunSpec) -> RunHandle: ...


def exit_reason(exitcode: int | None) -> str:
    """How a run process ended, in words: "killed by SIGKILL", "exit code 3"."""
    if exitcode is None:
        return "still running"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


class _Signals:
    """Stop and e-stop of a run: two events the run watches; setting them never blocks."""

    _stop: Any
    _estop: Any

    def stop(self) -> None:
        self._stop.set()

    def estop(self) -> None:
        self._estop.set()
        self._stop.set()

    @property
    def stop_requested(self) -> bool:
        return self._stop.is_set()


class LocalRunHandle(_Signals):
    def __init__(self, run_id: int, proc, conn, stop_event, estop_event, beat=None):
        self.run_id, self.proc, self.conn = run_id, proc, conn
        self._stop, self._estop = stop_event, estop_event
        self._beat = beat  # the dead-man's heartbeat: each read stamps it (RunSpec.deadman_s)
        self.pid = proc.pid
        self._exitcode: int | None = None
        self._closed = False

    def is_alive(self) -> bool:
        try:
            return not self._closed and self.proc.is_alive()
        except ValueError:  # closed meanwhile (reaped)
            return False

    @property
    def exitcode(self) -> int | None:
        return self._exitcode if self._closed else self.proc.exitcode

    def kill(self) -> None:
        if self.is_alive():
            self.proc.kill()

    def join(self, timeout: float | None = None) -> bool:
        if not self._closed:
            self.proc.join(timeout)
        return not self.is_alive()

    def recv(self, timeout: float) -> dict[str, Any] | None:
        if self._beat is not None:
            self._beat.value = time.monotonic()  # reading: the supervisor is there
        if self.conn.poll(timeout):
            return self.conn.recv()  # EOFError once the process has ended and all is read
        return None

    def close(self) -> None:
        """Reap the process (kill it if it is still there) and close the pipe."""
        if self._closed:
            return
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(10)
        self._exitcode = self.proc.exitcode
        try:
            self.conn.close()
        except OSError:
            pass
        try:
            self.proc.close()
            self._closed = True
        except ValueError:  # still running (could not be reaped): leave it to multiprocessing
            pass


class LocalProcessExecutor:
    """Each run in its own process on this host."""

    def __init__(self, start_method: str = "spawn"):
        self.ctx = mp.get_context(start_method)

    def start(self, spec: RunSpec) -> LocalRunHandle:
        reader, writer = self.ctx.Pipe(duplex=False)
        stop, estop = self.ctx.Event(), self.ctx.Event()
        beat = self.ctx.Value("d", time.monotonic(), lock=False)  # CLOCK_MONOTONIC: one clock for both
        proc = self.ctx.Process(target=process_main, args=(spec, writer, stop, estop, beat),
                                name=f"rollrace-run-{spec.run_id}", daemon=True)
        try:
            proc.start()
        finally:
            writer.close()  # only the child holds the write end: its end is our EOF
        return LocalRunHandle(spec.run_id, proc, reader, stop, estop, beat)


# --------------------------------------------------------------------------- in-process (thread)


class _Channel:
    """The shared state of a one-way in-process connection pair (see `queue_pipe`)."""

    def __init__(self, maxlen: int):
        self.items: deque = deque()
        self.maxlen = max(1, int(maxlen))
        self.cond = threading.Condition()
        self.writer_closed = False
        self.reader_closed = False


class QueueReader:
    """The read end: `poll(timeout)`, `recv()`, `close()`, as a `multiprocessing.Connection`'s
    (poll is True on EOF too; recv raises EOFError once the writer closed and all is read)."""

    def __init__(self, ch: _Channel):
        self._ch = ch

    def poll(self, timeout: float | None = 0.0) -> bool:
        ch = self._ch
        with ch.cond:
            if ch.reader_closed:
                raise OSError("handle is closed")
            return ch.cond.wait_for(lambda: ch.items or ch.writer_closed, timeout)

    def recv(self) -> Any:
        ch = self._ch
        with ch.cond:
            if ch.reader_closed:
                raise OSError("handle is closed")
            ch.cond.wait_for(lambda: ch.items or ch.writer_closed)
            if not ch.items:
                raise EOFError
            item = ch.items.popleft()
            ch.cond.notify_all()  # a writer waiting for room
            return item

    def close(self) -> None:
        ch = self._ch
        with ch.cond:
            ch.reader_closed = True
            ch.items.clear()
            ch.cond.notify_all()


class QueueWriter:
    """The write end: `send(obj)` (blocks while `maxlen` wait, as a full pipe does; OSError once
    the reader closed, as a broken pipe), `close()` (the reader's EOF)."""

    def __init__(self, ch: _Channel):
        self._ch = ch

    def send(self, obj: Any) -> None:
        ch = self._ch
        with ch.cond:
            ch.cond.wait_for(lambda: len(ch.items) < ch.maxlen or ch.reader_closed or ch.writer_closed)
            if ch.writer_closed:
                raise OSError("handle is closed")
            if ch.reader_closed:
                raise BrokenPipeError("the reader closed the connection")
            ch.items.append(obj)  # by reference: the run builds every message afresh
            ch.cond.notify_all()

    def close(self) -> None:
        ch = self._ch
        with ch.cond:
            ch.writer_closed = True
            ch.cond.notify_all()


def queue_pipe(maxlen: int = 1024) -> tuple[QueueReader, QueueWriter]:
    """A one-way in-process connection (reader, writer) with a Pipe's poll/recv/send/close."""
    ch = _Channel(maxlen)
    return QueueReader(ch), QueueWriter(ch)


class ThreadRunHandle(_Signals):
    """A run on a thread of this process. A thread cannot be killed: `kill` stops it (the
    loop ends at its next plant tick) and `close` waits for it, then leaves it to end."""

    def __init__(self, run_id: int, thread: threading.Thread, conn: QueueReader, stop_event, estop_event):
        self.run_id, self.thread, self.conn = run_id, thread, conn
        self._stop, self._estop = stop_event, estop_event
        self.pid = os.getpid()  # the server's own: there is no process of its own to signal
        self.failed = False  # run_process itself raised (it reports every run failure as a message)
        self._closed = False

    def is_alive(self) -> bool:
        return self.thread.is_alive()

    @property
    def exitcode(self) -> int | None:
        if self.thread.is_alive():
            return None
        return 1 if self.failed else 0

    def kill(self) -> None:
        self.estop()

    def join(self, timeout: float | None = None) -> bool:
        self.thread.join(timeout)
        return not self.thread.is_alive()

    def recv(self, timeout: float) -> dict[str, Any] | None:
        if self.conn.poll(timeout):
            return self.conn.recv()  # EOFError once the run has ended and all is read
        return None

    def close(self) -> None:
        """Stop the run if it is still going, wait for it (10 s at most), close the connection."""
        if self._closed:
            return
        self._closed = True
        if self.thread.is_alive():
            self.estop()
            self.thread.join(10)
        self.conn.close()  # a run still sending gets a broken pipe: it stops


class ThreadExecutor:
    """Each run on a thread of this process (the old in-process design): the same
    `run_process` as a run process runs, over an in-process queue instead of a pipe."""

    def __init__(self, maxlen: int = 1024):
        self.maxlen = maxlen

    def start(self, spec: RunSpec) -> ThreadRunHandle:
        reader, writer = queue_pipe(self.maxlen)
        stop, estop = threading.Event(), threading.Event()
        box: list[ThreadRunHandle] = []

        def main() -> None:
            try:
                run_process(spec, writer, stop, estop)  # never process_main: it os._exit's
            except BaseException:  # noqa: BLE001 - reported as the exit code, as a process's
                traceback.print_exc()
                if box:
                    box[0].failed = True
            finally:
                writer.close()

        thread = threading.Thread(target=main, name=f"rollrace-run-{spec.run_id}", daemon=True)
        handle = ThreadRunHandle(spec.run_id, thread, reader, stop, estop)
        box.append(handle)
        thread.start()
        return handle


def make_executor(name: str | None = "local", settings: Settings | None = None) -> Executor:
    """The executor a setting names: "local" (a process per run, the default), "thread", or
    "ray" (an actor per run on the cluster `settings.ray_address` names, else RAY_ADDRESS, else
    a local Ray; Ray is imported only here)."""
    key = (name or "local").strip().lower()
    if key == "local":
        return LocalProcessExecutor()
    if key == "thread":
        return ThreadExecutor()
    if key == "ray":
        from server.services.executor_ray import RayExecutor

        return RayExecutor(settings.ray_address if settings is not None else None)
    raise ValueError(f"unknown executor {name!r}: choose one of {', '.join(EXECUTORS)}")
