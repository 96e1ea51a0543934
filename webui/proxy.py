"""One public port for the Viser pages: FastAPI relays them from the local Viser servers.

Viser runs its own server (HTTP for its single-file client page, WebSocket for the scene)
on 127.0.0.1 and cannot be mounted in FastAPI, so this router relays it:

    GET /viser/            the live view's index.html (the whole client: one file)
    GET /viser/editor/     the track editor's index.html
    GET /viser/{path}      any other file the client asks for (today: none)
    WS  /viser             the live view's WebSocket, frames relayed both ways
    WS  /viser/editor      the track editor's WebSocket

The client derives its WebSocket URL from the page URL (ws://host/viser for a page at
http://host/viser/), and offers the subprotocol `viser-v<version>`, which is passed through
to Viser (it refuses a mismatched client). The upstream ports come from
`app.state.viser`: an object with `upstream_port(name)` for name "live" / "editor"
(`webui.scene.LiveScene`).
"""

from __future__ import annotations

import asyncio
import logging
import urllib.error
import urllib.request

from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect, WebSocketState

log = logging.getLogger("rollrace.webui")

router = APIRouter(include_in_schema=False)
UPSTREAM_HOST = "127.0.0.1"
_cache: dict[tuple[int, str, bool], tuple[bytes, str, str]] = {}  # the client page never changes


def _port(app, name: str) -> int:
    viser = getattr(app.state, "viser", None)
    port = viser.upstream_port(name) if viser is not None else None
    if port is None:
        raise HTTPException(status_code=503, detail=f"the {name} view is not running")
    return int(port)


def _fetch(port: int, path: str, gzip: bool) -> tuple[bytes, str, str]:
    req = urllib.request.Request(f"http://{UPSTREAM_HOST}:{port}/{path}",
                                 headers={"Accept-Encoding": "gzip" if gzip else "identity"})
    with urllib.request.urlopen(req, timeout=10) as resp:  # noqa: S310 - a fixed local URL
        return (resp.read(), resp.headers.get("Content-Type", "application/octet-stream"),
                resp.headers.get("Content-Encoding", "identity"))


async def _relay_get(request: Request, name: str, path: str) -> Response:
    port = _port(request.app, name)
    gzip = "gzip" in request.headers.get("accept-encoding", "")
    key = (port, path, gzip)
    if key not in _cache:
        try:
            _cache[key] = await asyncio.to_thread(_fetch, port, path, gzip)
        except urllib.error.HTTPError as exc:
            raise HTTPException(status_code=exc.code, detail="not found") from None
        except OSError as exc:
            raise HTTPException(status_code=502, detail=f"the {name} view does not answer: {exc}") from None
    body, ctype, encoding = _cache[key]
    headers = {"Cache-Control": "no-cache"}
    if encoding and encoding != "identity":
        headers["Content-Encoding"] = encoding
    return Response(body, media_type=ctype, headers=headers)


@router.get("/viser")
async def viser_redirect() -> RedirectResponse:
    return RedirectResponse("/viser/", status_code=307)


@router.get("/viser/editor")
async def editor_redirect() -> RedirectResponse:
    return RedirectResponse("/viser/editor/", status_code=307)


@router.get("/viser/")
async def viser_index(request: Request) -> Response:
    return await _relay_get(request, "live", "")


@router.get("/viser/editor/")
async def editor_index(request: Request) -> Response:
    return await _relay_get(request, "editor", "")


@router.get("/viser/editor/{path:path}")
async def editor_asset(request: Request, path: str) -> Response:
    return await _relay_get(request, "editor", path)


@router.get("/viser/{path:path}")
async def viser_asset(request: Request, path: str) -> Response:
    return await _relay_get(request, "live", path)


async def relay_websocket(websocket: WebSocket, port: int) -> None:
    """Relay one browser WebSocket to ws://127.0.0.1:port, frames both ways, until either closes."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    offered = list(websocket.scope.get("subprotocols") or [])
    protocols = [p for p in offered if p.startswith("viser-v")] or offered
    try:
        upstream = await connect(f"ws://{UPSTREAM_HOST}:{port}", subprotocols=protocols or None,
                                 max_size=None, compression=None, open_timeout=10, ping_interval=None)
    except Exception as exc:  # noqa: BLE001 - refused, timed out, bad handshake
        log.warning("viser relay: upstream %s refused: %s", port, exc)
        await websocket.close(code=1011)
        return
    await websocket.accept(subprotocol=upstream.subprotocol)

    async def browser_to_viser() -> None:
        while True:
            msg = await websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    async def viser_to_browser() -> None:
        async for msg in upstream:
            if isinstance(msg, bytes):
                await websocket.send_bytes(msg)
            else:
                await websocket.send_text(msg)

    tasks = [asyncio.create_task(browser_to_viser()), asyncio.create_task(viser_to_browser())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        for t in tasks:
            try:
                await t
            except (asyncio.CancelledError, ConnectionClosed, WebSocketDisconnect, RuntimeError):
                pass
            except Exception:  # noqa: BLE001 - a relay ends quietly, whoever closed first
                log.debug("viser relay task ended with an error", exc_info=True)
        await upstream.close()
        if websocket.application_state == WebSocketState.CONNECTED:
            try:
                await websocket.close()
            except (RuntimeError, WebSocketDisconnect):
                pass


@router.websocket("/viser")
async def viser_ws(websocket: WebSocket) -> None:
    try:
        port = _port(websocket.app, "live")
    except HTTPException:
        await websocket.close(code=1013)
        return
    await relay_websocket(websocket, port)


@router.websocket("/viser/editor")
async def editor_ws(websocket: WebSocket) -> None:
    try:
        port = _port(websocket.app, "editor")
    except HTTPException:
        await websocket.close(code=1013)
        return
    await relay_websocket(websocket, port)
