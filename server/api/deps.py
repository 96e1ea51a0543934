"""What the routes need, injected: the app's services and the operator check."""

from __future__ import annotations

from dataclasses import dataclass, field

from fastapi import HTTPException, Request
from fastapi.responses import JSONResponse

from server.api.read_cache import ReadCache
from server.errors import ServiceError
from server.services.heavy import HeavyWork
from server.services.jobs import JobManager
from server.services.operator_token import token_matches
from server.services.reads import Reads
from server.services.run_manager import RunManager
from server.services.runs import RunService
from server.services.study_jobs import StudyService
from server.services.tracks import TrackService
from server.settings import Settings

# A page's offset at most: past it a list is empty anyway, and beyond 2^63 SQLite's driver
# overflows (a 500) where PostgreSQL answers; the same bound as the ids' (32-bit columns).
OFFSET_MAX = 2 ** 31 - 1


@dataclass
class AppState:
    """The services the routes and the composition root's extensions (the live view) use; the
    Store is not among them (tests/test_layers.py): runs, tracks and the web UI's reads are the
    services over it."""

    settings: Settings
    runs: RunService
    tracks: TrackService
    reads: Reads
    manager: RunManager
    jobs: JobManager
    operator_token: str
    studies: StudyService | None = None  # None: POST /api/studies answers 503
    read_cache: ReadCache = field(default_factory=ReadCache)  # the hot reads' JSON
    # Where an operator finds the token: "environment" (ROLLRACE_OPERATOR_TOKEN, the settings) or
    # "printed" (made at start-up and printed to the server's stderr).
    token_source: str = "environment"
    heavy: HeavyWork | None = None  # reports, comparisons, deliveries, Parquet files


def error_response(exc: ServiceError) -> JSONResponse:
    """A ServiceError as the API answers it: {"detail"} with the class's status, and its
    Retry-After."""
    retry = exc.retry_after
    return JSONResponse({"detail": str(exc)}, status_code=exc.status_code,
                        headers={"Retry-After": str(retry)} if retry else None)


def app_state(request: Request) -> AppState:
    return request.app.state.rollrace


async def state(request: Request) -> AppState:
    """The routes' dependency. Async on purpose: FastAPI runs a plain-def dependency on its thread
    pool, a thread hop on every request, even for an async route."""
    return app_state(request)


TOKEN_HINTS = {
    "environment": "it is the ROLLRACE_OPERATOR_TOKEN the server was started with",
    "printed": "it was printed to the server's terminal when it started",
}


def token_hint(st: AppState) -> str:
    return TOKEN_HINTS.get(st.token_source, TOKEN_HINTS["environment"])


def require_operator(request: Request) -> None:
    """Writes (runs: start, stop, e-stop; tracks: create, update, delete, raceline jobs) need
    `Authorization: Bearer <token>`, the one operator token; reads need nothing."""
    st = app_state(request)
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not token_matches(given, st.operator_token):
        raise HTTPException(status_code=401,
                            detail=f"operator token missing or wrong (Authorization: Bearer <token>): {token_hint(st)}",
                            headers={"WWW-Authenticate": "Bearer"})
