"""What the routes need, injected: the app's services and the operator check."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, Sequence

from fastapi import HTTPException, Request
from fastapi.responses import JSONResponse

from server.api.read_cache import ReadCache
from server.errors import ServiceError
from server.services.heavy import HeavyWork
from server.services.jobs import JobManager
from server.services.operator_token import token_matches
from server.services.run_manager import RunManager
from server.services.study_jobs import StudyService
from server.settings import Settings

Row = dict[str, Any]


class RunStore(Protocol):
    """What the routes read of the store (server.db.store.Store, which server.api does not import:
    tests/test_layers.py): runs, their laps and samples, and the write generations the read
    cache keys on. Tracks go through server.services.tracks."""

    generation: int

    def run_generation(self, run_id: int) -> int: ...
    def get_run(self, run_id: int) -> Row | None: ...
    def list_runs(self, **filters: Any) -> list[Row]: ...
    def count_runs(self, **filters: Any) -> int: ...
    def update_run(self, run_id: int, notes: str | None = None, tags: Sequence[str] | None = None) -> Row: ...
    def delete_run(self, run_id: int) -> bool: ...
    def get_laps(self, run_id: int, out_lap: bool = False) -> list[Row]: ...
    def get_samples(self, run_id: int, lap: int | None = None) -> dict[str, list]: ...
    def get_track(self, track_id: int) -> Row | None: ...


# A page's offset at most: past it a list is empty anyway, and beyond 2^63 SQLite's driver
# overflows (a 500) where PostgreSQL answers; the same bound as the ids' (32-bit columns).
OFFSET_MAX = 2 ** 31 - 1


@dataclass
class AppState:
    settings: Settings
    store: RunStore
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
    """A ServiceError as the API answers it: {"detail"} with the class's status, and TooBusy's
    Retry-After."""
    retry = getattr(exc, "retry_after", None)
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
