"""The request body limit, enforced on the bytes that arrive (raw ASGI middleware).

A `Content-Length` over the limit is answered 413 before the app runs; a body without one
(`Transfer-Encoding: chunked`) is counted as its `http.request` messages arrive, and the
request is answered 413, with the app never seeing the rest, once the count passes the limit.
The route has not run by then when it reads its body first (every route here does: FastAPI
reads and parses the JSON body before calling the endpoint), so nothing is stored.
"""

from __future__ import annotations

import json


class BodyTooLarge(Exception):
    """Raised into the app's `receive` when the streamed body passes the limit."""


class BodyLimit:
    def __init__(self, app, max_bytes: int):
        self.app = app
        self.max_bytes = int(max_bytes)

    async def _reject(self, send) -> None:
        mb = self.max_bytes / (1024 * 1024)
        limit = f"{mb:g} MB" if mb >= 1 else f"{self.max_bytes} bytes"
        body = json.dumps({"detail": f"request body over {limit}"}).encode()
        await send({"type": "http.response.start", "status": 413,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                if value.isdigit() and int(value) > self.max_bytes:
                    await self._reject(send)
                    return
        seen = 0
        over = False
        answered = False  # our 413 went out: whatever the app sends after it is dropped

        async def counted_receive():
            nonlocal seen, over
            if over:
                raise BodyTooLarge(f"request body over {self.max_bytes} bytes")
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.max_bytes:
                    over = True
                    raise BodyTooLarge(f"request body over {self.max_bytes} bytes")
            return message

        async def guarded_send(message):
            nonlocal answered
            if not over:
                await send(message)
            elif not answered:  # the app's answer to a body cut short (400, 500...): a 413 instead
                answered = True
                await self._reject(send)

        try:
            await self.app(scope, counted_receive, guarded_send)
        except BodyTooLarge:
            pass
        except Exception:
            if not over:
                raise
        if over and not answered:
            answered = True
            await self._reject(send)
