"""The composition root: the served app is the server's API with the web UI mounted.

`rollrace serve` and the end-to-end tests build the app here; nothing below this package knows
that a web UI exists (the pages talk to the API over HTTP and WebSocket only)."""

from __future__ import annotations

from fastapi import FastAPI

from server.api.deps import AppState
from server.app import create_api
from server.settings import Settings, get_settings
from webui import proxy
from webui.pages import router as pages_router


def _live_scene(app: FastAPI, state: AppState):
    """The Viser live view and track editor, started with the services and stopped before them."""
    from webui.scene import LiveScene

    scene = LiveScene(state.store, state.manager, state.jobs, state.settings, operator_token=state.operator_token).start()
    app.state.viser = scene
    return scene.stop


def create_app(settings: Settings | None = None, live_view: bool = True) -> FastAPI:
    """The whole product: API, dashboard pages, and Viser's views relayed under /viser/."""
    app = create_api(settings or get_settings(), extensions=[_live_scene] if live_view else [])
    app.include_router(pages_router)
    app.include_router(proxy.router)  # Viser's live view and editor under /viser/
    return app
