"""Live telemetry: a thread-safe publish/subscribe hub between run threads and WebSockets.

Run threads call `publish` (never blocks: each subscriber has a bounded buffer, and a slow
subscriber loses its oldest messages). Consumers read a `Subscription` either from asyncio
(`await sub.get()`, `async for msg in sub`) or from a thread (`sub.get_sync(timeout)`).
A subscription to one run ends after that run's final message
`{"type": "final", "run_id", "status", "error"}`; subscribing to a run that has already
ended yields its final message at once (the hub remembers the last finals).
"""

from __future__ import annotations

import asyncio
import threading
from collections import OrderedDict, deque
from typing import Any

Message = dict[str, Any]


class Subscription:
    """One consumer's bounded buffer of messages of one run (run_id None: every run)."""

    def __init__(self, hub: "LiveHub", run_id: int | None, maxlen: int):
        self.hub, self.run_id = hub, run_id
        self.dropped = 0  # messages lost because this consumer was too slow
        self._buf: deque[Message] = deque()
        self._maxlen = maxlen
        self._cond = threading.Condition()
        self._closed = False  # no more messages will arrive (final seen, or closed)
        self._ended = False  # the consumer has taken the last message
        self._loop: asyncio.AbstractEventLoop | None = None
        self._event: asyncio.Event | None = None
        self._wake_pending = False

    # --- producer side (any thread) ---------------------------------------------------------

    def _push(self, msg: Message, last: bool = False) -> None:
        with self._cond:
            if self._closed:
                return
            if len(self._buf) >= self._maxlen:
                self._buf.popleft()
                self.dropped += 1
            self._buf.append(msg)
            if last:
                self._closed = True
            self._cond.notify_all()
            self._wake_locked()

    def _wake_locked(self) -> None:
        loop = self._loop
        if loop is None or self._wake_pending:
            return
        self._wake_pending = True
        try:
            loop.call_soon_threadsafe(self._wake)
        except RuntimeError:  # the consumer's loop is closed
            self._wake_pending = False

    def _wake(self) -> None:  # runs on the consumer's event loop
        with self._cond:
            self._wake_pending = False
        if self._event is not None:
            self._event.set()

    # --- consumer side ----------------------------------------------------------------------

    def _take_locked(self) -> Message | None:
        if self._buf:
            msg = self._buf.popleft()
            if self._closed and not self._buf:
                self._ended = True
            return msg
        if self._closed:
            self._ended = True
        return None

    def get_nowait(self) -> Message | None:
        """The oldest buffered message, or None."""
        with self._cond:
            return self._take_locked()

    def get_sync(self, timeout: float | None = None) -> Message | None:
        """Block (a thread, not the event loop) until a message arrives; None on timeout/end."""
        with self._cond:
            if not self._buf and not self._closed:
                self._cond.wait_for(lambda: self._buf or self._closed, timeout)
            return self._take_locked()

    async def get(self) -> Message | None:
        """Await the next message; None once the subscription has ended."""
        while True:
            with self._cond:
                msg = self._take_locked()
                if msg is not None or self._ended:
                    return msg
                loop = asyncio.get_running_loop()
                if self._loop is not loop:
                    self._loop, self._event = loop, asyncio.Event()
                self._event.clear()
            await self._event.wait()

    def __aiter__(self):
        return self

    async def __anext__(self) -> Message:
        msg = await self.get()
        if msg is None:
            raise StopAsyncIteration
        return msg

    @property
    def ended(self) -> bool:
        return self._ended

    def close(self) -> None:
        """Unsubscribe; a pending `get` returns None."""
        self.hub._remove(self)
        with self._cond:
            self._closed = True
            self._buf.clear()
            self._cond.notify_all()
            self._wake_locked()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    async def __aenter__(self):
        return self

    async def __aexit__(self, *exc):
        self.close()


class LiveHub:
    """Fan-out of run messages to subscribers; publish never blocks the run."""

    def __init__(self, maxlen: int = 500, remember_finals: int = 1000):
        self.maxlen = maxlen
        self._lock = threading.Lock()
        self._subs: dict[int | None, set[Subscription]] = {}
        self._finals: OrderedDict[int, Message] = OrderedDict()
        self._remember = remember_finals

    def subscribe(self, run_id: int | None = None, maxlen: int | None = None) -> Subscription:
        """Messages of run `run_id` (None: of every run, never ending on a final)."""
        sub = Subscription(self, run_id, maxlen or self.maxlen)
        with self._lock:
            final = self._finals.get(run_id) if run_id is not None else None
            if final is None:
                self._subs.setdefault(run_id, set()).add(sub)
        if final is not None:
            sub._push(final, last=True)
        return sub

    def final_of(self, run_id: int) -> Message | None:
        """The run's final, while it is remembered (it goes out before the database has it)."""
        with self._lock:
            return self._finals.get(run_id)

    def has_subscribers(self, run_id: int) -> bool:
        with self._lock:
            return bool(self._subs.get(run_id)) or bool(self._subs.get(None))

    def publish(self, run_id: int, msg: Message) -> None:
        with self._lock:
            subs = list(self._subs.get(run_id, ())) + list(self._subs.get(None, ()))
        for sub in subs:
            sub._push(msg)

    def publish_final(self, run_id: int, status: str, error: str | None = None) -> None:
        """The run's last message: its subscriptions end after it."""
        msg = {"type": "final", "run_id": run_id, "status": status, "error": error}
        with self._lock:
            self._finals[run_id] = msg
            self._finals.move_to_end(run_id)
            while len(self._finals) > self._remember:
                self._finals.popitem(last=False)
            subs = list(self._subs.pop(run_id, ()))
            every = list(self._subs.get(None, ()))
        for sub in subs:
            sub._push(msg, last=True)
        for sub in every:
            sub._push(msg)

    def forget(self, run_id: int) -> None:
        """Drop the remembered final of a run (e.g. when it is deleted)."""
        with self._lock:
            self._finals.pop(run_id, None)

    def _remove(self, sub: Subscription) -> None:
        with self._lock:
            subs = self._subs.get(sub.run_id)
            if subs is not None:
                subs.discard(sub)
                if not subs:
                    del self._subs[sub.run_id]
