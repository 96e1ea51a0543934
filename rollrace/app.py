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

    scene = LiveScene(state.reads, state.tracks, state.manager, state.jobs, state.settings,
                      operator_token=state.operator_token, studies=state.studies).start()
    app.state.viser = scene
    return scene.stop


def study_launcher(settings: Settings):
    """What starts a posted study: its driver in a process of its own (rollrace.study_launcher);
    None when ROLLRACE_STUDY_EXECUTOR=off. Ray is not imported here (only the driver does)."""
    if settings.study_executor == "off":
        return None
    from rollrace.study_launcher import StudyLauncher

    return StudyLauncher(settings.database_url, settings.data_dir, settings.study_executor)


def create_app(settings: Settings | None = None, live_view: bool = True, launcher=None) -> FastAPI:
    """The whole product: API, dashboard pages, and Viser's views relayed under /viser/.
    `launcher`: the study launcher (default: study_launcher(settings))."""
    settings = settings or get_settings()
    app = create_api(settings, extensions=[_live_scene] if live_view else [],
                     study_launcher=launcher if launcher is not None else study_launcher(settings))
    app.include_router(pages_router)
    app.include_router(proxy.router)  # Viser's live view and editor under /viser/
    return app
