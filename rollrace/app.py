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


def foxglove_live(host: str, port: int):
    """The extension that serves the live run on Foxglove's WebSocket protocol (`rollrace serve
    --foxglove`); the server is at app.state.foxglove. FoxglovePortError when it cannot listen."""
    def extension(app: FastAPI, state: AppState):
        from server.services.foxglove_live import FoxgloveLive

        live = FoxgloveLive(lambda: state.manager.subscribe(None), state.reads, host=host, port=port).start()
        app.state.foxglove = live
        return live.stop

    return extension


def study_launcher(settings: Settings):
    """What starts a posted study: its driver in a process of its own (rollrace.study_launcher);
    None when ROLLRACE_STUDY_EXECUTOR=off. Ray is not imported here (only the driver does)."""
    if settings.study_executor == "off":
        return None
    from rollrace.study_launcher import StudyLauncher

    return StudyLauncher(settings.database_url, settings.data_dir, settings.study_executor)


def create_app(settings: Settings | None = None, live_view: bool = True, launcher=None,
               foxglove_port: int | None = None, foxglove_host: str | None = None) -> FastAPI:
    """The whole product: API, dashboard pages, and Viser's views relayed under /viser/.
    `launcher`: the study launcher (default: study_launcher(settings)); `foxglove_port`: also serve
    the live run on Foxglove's WebSocket protocol there (0: any free port), bound to foxglove_host
    (default settings.host)."""
    settings = settings or get_settings()
    extensions = [_live_scene] if live_view else []
    if foxglove_port is not None:
        extensions.append(foxglove_live(foxglove_host or settings.host, foxglove_port))
    app = create_api(settings, extensions=extensions,
                     study_launcher=launcher if launcher is not None else study_launcher(settings))
    app.include_router(pages_router)
    app.include_router(proxy.router)  # Viser's live view and editor under /viser/
    return app
