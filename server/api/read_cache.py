"""Cached JSON of the dashboard's hot reads (the runs list, a run's laps and samples).

A dashboard polls the same few URLs many times a second per viewer, and a finished run's laps
never change. Each response is kept as its JSON bytes under the store's write generation of
what it shows (the store's counters, read through server.services.runs.RunService:
`generation()`, bumped by every write this server makes, for the runs list;
`run_generation(id)`, bumped by a run's lap and sample writes, for its laps
and samples, so a live run's laps leave another run's cached), so a read after a write always
sees it; `max_age_s` bounds what a second server writing to the same database
can leave stale. The cache hit never leaves the event loop: no thread hop, no query, no
serialization.

`FastReads` (raw ASGI middleware) answers a GET whose entry is current before the app routes
it: under load, routing, dependency solving and the response machinery were ~80 % of a cached
read's server time. It only serves what a route stored through `respond` and then answered with
status 200 (headers included, e.g. a page's X-Total-Count), under that route's own generation
rule, so it can serve nothing the route would not have.
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections import OrderedDict
from contextvars import ContextVar
from typing import Any, Awaitable, Callable

from fastapi import Response
from starlette.concurrency import run_in_threadpool

MAX_BYTES = 64 * 2**20  # whole cache
MAX_ENTRY_BYTES = 8 * 2**20  # one response (a long run's samples are larger: not kept)

# Per request, set by FastReads: key -> generation of each entry `respond` served or stored, so
# the middleware attaches the response's headers to exactly that entry.
_served: ContextVar[dict[str, int] | None] = ContextVar("read_cache_served", default=None)


class ReadCache:
    def __init__(self, max_age_s: float = 2.0, max_bytes: int = MAX_BYTES):
        self.max_age_s, self.max_bytes = max_age_s, max_bytes
        # key -> [generation, stored at, body, generation_of, headers (None until FastReads saw
        # the route answer it)]
        self._entries: OrderedDict[str, list] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self._inflight: dict[tuple[str, int], asyncio.Future] = {}  # one query per key and generation
        self.hits = self.misses = self.fast_hits = 0

    def _get(self, key: str, generation: int) -> bytes | None:
        with self._lock:
            e = self._entries.get(key)
            if e is None or e[0] != generation or not time.monotonic() - e[1] < self.max_age_s:
                return None
            self._entries.move_to_end(key)
            return e[2]

    def _put(self, key: str, generation: int, body: bytes, generation_of: Callable[[], int]) -> None:
        if len(body) > MAX_ENTRY_BYTES:
            return
        with self._lock:
            old = self._entries.pop(key, None)
            if old is not None:
                self._bytes -= len(old[2])
            self._entries[key] = [generation, time.monotonic(), body, generation_of, None]
            self._bytes += len(body)
            while self._bytes > self.max_bytes and self._entries:
                _, (_, _, b) = self._entries.popitem(last=False)
                self._bytes -= len(b)

    def fast_get(self, key: str) -> tuple[list, bytes] | None:
        """(headers, body) of a current entry the route has answered with, else None."""
        with self._lock:
            e = self._entries.get(key)
            if e is None or e[4] is None or not time.monotonic() - e[1] < self.max_age_s:
                return None
            generation, body, generation_of, headers = e[0], e[2], e[3], e[4]
        if generation_of() != generation:
            return None
        self.hits += 1  # fast_hits: the part of the hits answered before routing
        self.fast_hits += 1
        return headers, body

    def attach(self, key: str, generation: int, headers: list) -> None:
        """The route answered `key` at `generation` with these headers (status 200)."""
        with self._lock:
            e = self._entries.get(key)
            if e is not None and e[0] == generation:
                e[4] = list(headers)

    async def respond(self, key: str, generation_of: Callable[[], int], fetch: Callable[[], Any] | None = None,
                      afetch: Callable[[], Awaitable[Any]] | None = None) -> Response:
        """The JSON of fetch() (run on the thread pool on a miss), or of `await afetch()` (work
        that runs elsewhere: a worker process), from the cache while generation_of() (the
        store's write generation of what it reads) has not moved."""
        async def compute() -> bytes:
            return _encode(await afetch()) if afetch is not None else await run_in_threadpool(lambda: _encode(fetch()))

        if not self.max_age_s > 0:  # off: every request its own query, as without a cache
            self.misses += 1
            return Response(content=await compute(), media_type="application/json")
        generation = generation_of()  # read before the query: a write during it makes this entry old
        served = _served.get()
        if served is not None:
            served[key] = generation
        body = self._get(key, generation)
        if body is not None:
            self.hits += 1
            return Response(content=body, media_type="application/json")
        # Single flight: when an entry goes old, every client polling it misses at once; they
        # wait for one query instead of queueing fifty on the thread pool (that queue was the
        # p99 of the cached reads: ~5x their median).
        flight = self._inflight.get((key, generation))
        if flight is not None:
            self.hits += 1
            return Response(content=await asyncio.shield(flight), media_type="application/json")
        self.misses += 1
        flight = asyncio.get_running_loop().create_future()
        self._inflight[(key, generation)] = flight
        try:
            body = await compute()
        except BaseException as exc:
            flight.set_exception(exc)
            flight.exception()  # retrieved: no "never retrieved" warning when nobody else waited
            raise
        finally:
            self._inflight.pop((key, generation), None)
        flight.set_result(body)
        self._put(key, generation, body, generation_of)
        return Response(content=body, media_type="application/json")


def _encode(obj: Any) -> bytes:
    return json.dumps(obj, ensure_ascii=False, allow_nan=False, separators=(",", ":")).encode()


def cache_key(request) -> str:
    """The path and query as sent (the whole URL object is not needed, and costs)."""
    return _scope_key(request.scope)


def _scope_key(scope) -> str:
    q = scope.get("query_string", b"")
    return scope["path"] + ("?" + q.decode("latin-1") if q else "")


class FastReads:
    """Raw ASGI middleware: a GET the read cache can answer is answered here, unrouted."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http" or scope["method"] != "GET":
            await self.app(scope, receive, send)
            return
        state = getattr(getattr(scope.get("app"), "state", None), "rollrace", None)
        cache = getattr(state, "read_cache", None)
        if cache is None:
            await self.app(scope, receive, send)
            return
        key = _scope_key(scope)
        hit = cache.fast_get(key)
        if hit is not None:
            headers, body = hit
            await send({"type": "http.response.start", "status": 200, "headers": headers})
            await send({"type": "http.response.body", "body": body})
            return
        served: dict[str, int] = {}
        token = _served.set(served)
        start: dict = {}

        async def watch(message):
            if message["type"] == "http.response.start":
                start.update(message)
            await send(message)

        try:
            await self.app(scope, receive, watch)
        finally:
            _served.reset(token)
        if start.get("status") == 200 and key in served:
            cache.attach(key, served[key], start.get("headers", []))
