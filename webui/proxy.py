"""One public port for the Viser pages: FastAPI relays them from the local Viser servers.

Viser runs its own server (HTTP for its single-file client page, WebSocket for the scene)
on 127.0.0.1 and cannot be mounted in FastAPI, so this router relays it:

    GET /viser/            the live view's index.html (the whole client: one file);
                           /viser/?run=ID&t=12.3 opens the replay of finished run ID at t = 12.3 s
    GET /viser/editor/     the track editor's index.html
    GET /viser/{path}      any other file the client asks for (today: none)
    WS  /viser             the live view's WebSocket, frames relayed both ways
    WS  /viser/editor      the track editor's WebSocket

The client derives its WebSocket URL from the page URL (ws://host/viser for a page at
http://host/viser/), and offers the subprotocol `viser-v<version>`, which is passed through
to Viser (it refuses a mismatched client). The client drops the page's query from that URL,
so the live view's page carries a few lines of script (REPLAY_QUERY_JS) that hand `run` and `t`
to it as viser's own `?websocket=` override, which keeps them: the WebSocket relay passes its
query on to Viser's, where `webui.scene.LiveScene` reads it per client. The upstream ports come from
`app.state.viser`: an object with `upstream_port(name)` for name "live" / "editor"
(`webui.scene.LiveScene`).
"""

from __future__ import annotations

import asyncio
import gzip as gzip_codec
import logging
import urllib.error
import urllib.request
from urllib.parse import parse_qs, urlencode, urlsplit

from fastapi import APIRouter, HTTPException, Request, WebSocket
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect, WebSocketState

log = logging.getLogger("rollrace.webui")

router = APIRouter(include_in_schema=False)
UPSTREAM_HOST = "127.0.0.1"
_cache: dict[tuple[int, str, bool], tuple[bytes, str, str]] = {}  # the client page never changes
QUERY_KEYS = ("run", "t")  # what the live view's page hands to its WebSocket
# Runs before viser's client (first in <head>): a page opened with ?run= or ?t= connects with
# ?websocket=ws(s)://host/viser?run=..&t=.. (the override viser's client reads), replacing the URL
# without reloading the page.
REPLAY_QUERY_JS = r"""<script>(function () {
  var q = new URLSearchParams(location.search);
  if (q.has("websocket") || !(q.has("run") || q.has("t"))) return;
  var own = new URLSearchParams();
  ["run", "t"].forEach(function (k) { if (q.has(k)) own.set(k, q.get(k)); });
  var ws = (location.protocol === "https:" ? "wss://" : "ws://") + location.host
    + location.pathname.replace(/\/+$/, "") + "?" + own.toString();
  q.set("websocket", ws);
  history.replaceState(null, "", location.pathname + "?" + q.toString() + location.hash);
})();</script>"""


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


def _fetch_index(port: int, path: str, gzip: bool) -> tuple[bytes, str, str]:
    """The live view's page with REPLAY_QUERY_JS first in its <head>."""
    body, ctype, _ = _fetch(port, path, False)
    page = body.decode("utf-8").replace("<head>", "<head>" + REPLAY_QUERY_JS, 1)
    data = page.encode("utf-8")
    return (gzip_codec.compress(data, 6), ctype, "gzip") if gzip else (data, ctype, "identity")


async def _relay_get(request: Request, name: str, path: str) -> Response:
    port = _port(request.app, name)
    gzip = "gzip" in request.headers.get("accept-encoding", "")
    key = (port, path, gzip)
    if key not in _cache:
        fetch = _fetch_index if name == "live" and path == "" else _fetch
        try:
            _cache[key] = await asyncio.to_thread(fetch, port, path, gzip)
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


async def relay_websocket(websocket: WebSocket, port: int, query: str = "") -> None:
    """Relay one browser WebSocket to ws://127.0.0.1:port[/?query], frames both ways, until either closes."""
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed

    offered = list(websocket.scope.get("subprotocols") or [])
    protocols = [p for p in offered if p.startswith("viser-v")] or offered
    try:
        url = f"ws://{UPSTREAM_HOST}:{port}/" + (f"?{query}" if query else "")
        upstream = await connect(url, subprotocols=protocols or None,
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
    query = urlencode([(k, v) for k, v in websocket.query_params.multi_items() if k in QUERY_KEYS])
    await relay_websocket(websocket, port, query)


@router.websocket("/viser/editor")
async def editor_ws(websocket: WebSocket) -> None:
    try:
        port = _port(websocket.app, "editor")
    except HTTPException:
        await websocket.close(code=1013)
        return
    await relay_websocket(websocket, port)


def client_query(server, client) -> dict[str, str]:
    """The query of the URL a client's WebSocket reached Viser with (webui.proxy passes the page's
    `run` and `t` on). Viser 1.1 keeps each client's websockets connection, with its request, in
    its WebSocket server and has no public accessor for it (a ClientHandle offers its scene, GUI,
    camera, localStorage and renders only), so this reads it and gives {} if it moved."""
    try:
        conn = server._websock_server._live_connections.get(client.client_id)
        path = conn.request.path if conn is not None and conn.request is not None else ""
    except AttributeError:
        return {}
    return {k: v[0] for k, v in parse_qs(urlsplit(path).query).items() if v}
