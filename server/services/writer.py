"""The store writer: every database write of the run manager, on one thread, in order.

Callers (the run supervisors, stop, e-stop) only append to the buffer: they never wait for the
database, and the run processes never see it. Writes are done first in, first out, so a run's
laps are stored before its terminal status. A write that fails because the database is
unavailable (`Unavailable`: connection refused, lost, "database is locked" past the busy
timeout) stays at the head of the buffer and is retried every `retry_s` (doubling up to
`max_retry_s`) until the database is back: nothing is dropped during an outage, and
`outage` says why it is waiting. A write the database refuses for good (NotFound, Conflict,
InvalidInput: e.g. a deleted run) is logged and dropped; any other error is retried
UNEXPECTED_TRIES times, then logged and dropped. The thread never dies: every error
is caught. Each write may have an `on_done(result, error)` callback, run on the writer's thread.

Laps are never dropped, so the buffer has no bound on them (a lap is ~400 samples; a run's
laps are bounded by its length); live-view messages never come here (they are dropped upstream,
in the run process's outbox, when nobody reads them).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable

from server.errors import ServiceError, Unavailable

log = logging.getLogger(__name__)

UNEXPECTED_TRIES = 10  # an error that is neither Unavailable nor a refusal: tries before dropping

Done = Callable[[Any, BaseException | None], None]


@dataclass
class _Write:
    what: str
    fn: Callable[[], Any]
    on_done: Done | None
    tries: int = 0


class StoreWriter:
    def __init__(self, store, retry_s: float = 0.25, max_retry_s: float = 2.0, name: str = "store-writer"):
        self.store = store
        self.retry_s, self.max_retry_s = retry_s, max_retry_s
        self._q: deque[_Write] = deque()
        self._cond = threading.Condition()
        self._closing = False
        self._deadline: float | None = None
        self.outage: str | None = None  # why writes are waiting (the database's error), None when fine
        self.outage_since: float | None = None
        self.written = 0
        self.retries = 0
        self.dropped: list[str] = []  # refused writes (what, error), the last 100
        self.thread = threading.Thread(target=self._run, name=name, daemon=True)  # the writer's one thread, for health checks
        self.thread.start()

    # --- callers ------------------------------------------------------------------------------

    def submit(self, what: str, fn: Callable[[], Any], on_done: Done | None = None) -> None:
        """Queue `fn()` (a store call); returns at once."""
        with self._cond:
            self._q.append(_Write(what, fn, on_done))
            self._cond.notify()

    def pending(self) -> int:
        with self._cond:
            return len(self._q)

    def is_alive(self) -> bool:
        return self.thread.is_alive()

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until the buffer is empty (True) or the time-out."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while self._q:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cond.wait(left if left is not None else 0.5)
        return True

    def close(self, timeout: float = 10.0) -> int:
        """Write what is buffered (for at most `timeout`), then stop; how many writes were lost."""
        with self._cond:
            self._closing = True
            self._deadline = time.monotonic() + timeout
            self._cond.notify_all()
        self.thread.join(timeout + 5.0)
        with self._cond:
            lost = list(self._q)
            self._q.clear()
        for w in lost:
            log.error("store writer closed with the database unavailable: %s not written", w.what)
            self._done(w, None, Unavailable(f"not written ({self.outage or 'writer closed'})"))
        return len(lost)

    # --- the thread ---------------------------------------------------------------------------

    @staticmethod
    def _done(w: _Write, result: Any, error: BaseException | None) -> None:
        if w.on_done is None:
            return
        try:
            w.on_done(result, error)
        except Exception:  # noqa: BLE001 - a callback never takes the writer down
            log.exception("store writer: the callback of %s failed", w.what)

    def _run(self) -> None:
        delay = self.retry_s
        while True:
            with self._cond:
                while not self._q and not self._closing:
                    self._cond.wait()
                if not self._q:
                    return
                if self._closing and self._deadline is not None and time.monotonic() > self._deadline:
                    return
                w = self._q[0]
            try:
                result = w.fn()
            except Unavailable as exc:  # the database is away: keep the write, retry
                w.tries += 1
                self.retries += 1
                if self.outage is None:
                    self.outage_since = time.monotonic()
                    log.warning("database unavailable, %d write(s) waiting: %s", self.pending(), exc)
                self.outage = str(exc)
                with self._cond:
                    self._cond.wait(delay)  # close() wakes it
                delay = min(self.max_retry_s, delay * 2)
                continue
            except ServiceError as exc:  # refused for good: log and drop
                log.warning("store writer: %s refused: %s", w.what, exc)
                self._pop(w)
                self.dropped = (self.dropped + [f"{w.what}: {exc}"])[-100:]
                self._done(w, None, exc)
                continue
            except Exception as exc:  # noqa: BLE001 - unexpected (a driver's odd error, or a bug)
                w.tries += 1
                if w.tries < UNEXPECTED_TRIES:  # may be the outage in another guise: retry a while
                    log.warning("store writer: %s failed (try %d): %s", w.what, w.tries, exc)
                    with self._cond:
                        self._cond.wait(delay)
                    delay = min(self.max_retry_s, delay * 2)
                    continue
                log.exception("store writer: %s failed %d times: dropped", w.what, w.tries)
                self._pop(w)
                self.dropped = (self.dropped + [f"{w.what}: {type(exc).__name__}: {exc}"])[-100:]
                self._done(w, None, exc)
                continue
            if self.outage is not None:
                log.warning("database back after %.1f s", time.monotonic() - (self.outage_since or time.monotonic()))
            self.outage, self.outage_since, delay = None, None, self.retry_s
            self.written += 1
            self._pop(w)
            self._done(w, result, None)

    def _pop(self, w: _Write) -> None:
        with self._cond:
            if self._q and self._q[0] is w:
                self._q.popleft()
            self._cond.notify_all()
