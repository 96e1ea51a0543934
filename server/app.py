"""The API's FastAPI factory: the services start and stop with the app (lifespan).

This is the server layer's app: routes under /api, the store and the services. The app users
get, with the web UI mounted, is composed one layer up (`rollrace.app.create_app`), which hands
its start-up hooks in as `extensions`."""

from __future__ import annotations

import gc
import json
import logging
import secrets
import sys
import time
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Callable, Sequence

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse

from server.api import compare, live, operator, runs, studies, tracks
from server.api.deps import AppState, error_response
from server.api.docs import add_docs
from server.api.heavy_gate import HeavyGate
from server.api.read_cache import FastReads, ReadCache
from server.errors import ServiceError
from server.services.schemas import Health
from server.services.schemas_studies import StudySpec
from server.settings import Settings, get_settings

log = logging.getLogger("rollrace.server")
L_TRACK = Path(__file__).resolve().parents[1] / "tracks" / "l_track.json"
MAX_BODY_BYTES = 8 * 1024 * 1024  # a track of 100 000 points is ~3 MB of JSON


def _seed_tracks(store) -> None:
    """The L-track is there on first run, so a new user can race straight away."""
    if store.list_tracks() or not L_TRACK.is_file():
        return
    data = json.loads(L_TRACK.read_text())
    name = data.pop("name", "L-track")
    store.create_track(name, data)


# Called once the services are up; returns what to call at shutdown (or None).
Extension = Callable[[FastAPI, AppState], Callable[[], None] | None]


def create_api(settings: Settings | None = None, extensions: Sequence[Extension] = (),
               study_launcher: object | None = None) -> FastAPI:
    """`study_launcher`: what starts a posted study (server.services.study_jobs.StudyLauncher),
    given by the composition root; None: POST /api/studies answers 503."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        from server.db.store import Store
        from server.services.jobs import JobManager
        from server.services.heavy import HeavyWork
        from server.services.reads import Reads
        from server.services.run_manager import RunManager
        from server.services.runs import RunService
        from server.services.study_jobs import StudyService
        from server.services.tracks import TrackService

        store = Store(settings.database_url)
        _seed_tracks(store)
        manager = RunManager(store, settings)
        jobs = JobManager(store, manager.racelines)
        token = settings.operator_token
        if not token:
            token = secrets.token_urlsafe(18)
            print(f"rollrace: operator token for this server (set ROLLRACE_OPERATOR_TOKEN to choose one): {token}",
                  file=sys.stderr, flush=True)
        studies_svc = StudyService(store, settings.data_dir, study_launcher)
        heavy = HeavyWork(settings.database_url, settings.heavy_workers, settings.heavy_queue)
        reads = Reads(store)
        # The routes and the live view reach the store through these services only. The Store
        # is on app.state for whoever composes the app (the tests write their rows through it:
        # the read cache keys on its write generations, which another Store would not bump).
        app.state.store = store
        app.state.rollrace = AppState(settings, RunService(store, reads), TrackService(store), reads, manager,
                                      jobs, token, studies_svc,
                                      read_cache=ReadCache(max_age_s=settings.read_cache_max_age_s),
                                      token_source="environment" if settings.operator_token else "printed",
                                      heavy=heavy)
        stops = [ext(app, app.state.rollrace) for ext in extensions]
        # Everything loaded so far (NumPy, CasADi, SQLAlchemy, the app) lives as long as the
        # server: out of the collector's sight, a full collection no longer walks it (a pause
        # that showed in the reads' p99 under load).
        gc.freeze()
        try:
            yield
        finally:
            for stop in reversed(stops):
                if stop is not None:
                    stop()
            # The stop after SIGTERM has a budget (settings.shutdown_s, with uvicorn's grace before
            # it): study drivers and run processes still alive at its end are killed, which is
            # safe, a run is stored whole or not and its robot gets the dead-man's soft stop.
            deadline = time.monotonic() + settings.shutdown_s
            heavy.close()
            studies_svc.close(timeout_s=settings.shutdown_s / 2)
            jobs.shutdown(wait=False)
            manager.shutdown(timeout=max(1.0, deadline - time.monotonic()))
            store.close()

    # FastAPI's native OpenTelemetry: nothing here exports it, and its per-request provider
    # checks were ~10 % of a cached read's time.
    app = FastAPI(title="rollrace mission control", version="0.1.0", lifespan=lifespan,
                  description="Tracks, racelines, roll ON/OFF runs, live telemetry and lap reports.",
                  telemetry={"tracing": False, "metrics": False, "logs": False},
                  docs_url=None, redoc_url=None)  # FastAPI's pages load from a CDN: ours are offline (add_docs)
    # Innermost: heavy requests refused before routing while every worker place is taken (after
    # the read cache had its chance at them).
    app.add_middleware(HeavyGate)
    # Inside CORS, which adds its headers per request: cached reads answered before routing.
    app.add_middleware(FastReads)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           expose_headers=["X-Total-Count", "Link"],
                           allow_headers=["*"])

    from server.api.limits import BodyLimit  # counts a chunked body too (no Content-Length)

    # Raw ASGI (no BaseHTTPMiddleware, which costs every request a task and a stream): it
    # answers a Content-Length over the limit with 413 before the app runs.
    app.add_middleware(BodyLimit, max_bytes=MAX_BODY_BYTES)

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError):
        # Store and service errors are one hierarchy; each class carries its HTTP status.
        return error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError):
        # One line per problem, without echoing the input (a bad 10^6-point body stays small).
        problems = []
        for err in exc.errors()[:5]:
            where = ".".join(str(p) for p in err.get("loc", ()) if p != "body") or "body"
            problems.append(f"{where}: {err.get('msg', 'invalid')}")
        return JSONResponse({"detail": "; ".join(problems) or "invalid request"}, status_code=422)

    @app.get("/api/health", tags=["health"], response_model_exclude_unset=True)
    async def health(request: Request) -> Health:  # async: no thread pool to queue behind (it reads memory only)
        # {"status": "ok" | "degraded", "reason", "db", "runs"}: the run manager's last
        # background probe of the store (<= 1 s old), its writer's backlog, its threads.
        return request.app.state.rollrace.manager.health()

    for module in (tracks, runs, compare, live, studies, operator):
        app.include_router(module.router)
    _document_raw_bodies(app, (StudySpec,))
    add_docs(app)
    return app


def _document_raw_bodies(app: FastAPI, models) -> None:
    """Put the models of bodies a route reads raw (a study spec: JSON or TOML) in /openapi.json's
    components, where the route's `openapi_extra` refers to them by name."""
    make = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = make()
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            for model in models:
                spec = model.model_json_schema(ref_template="#/components/schemas/{model}")
                components.update(spec.pop("$defs", {}))
                components[model.__name__] = spec
        return app.openapi_schema

    app.openapi = openapi
