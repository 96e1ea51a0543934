"""What the routes need, injected: the app's services and the operator check."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import HTTPException, Request
from fastapi.responses import JSONResponse

from server.errors import ServiceError
from server.services.operator_token import token_matches


# A page's offset at most: past it a list is empty anyway, and beyond 2^63 SQLite's driver
# overflows (a 500) where PostgreSQL answers; the same bound as the ids' (32-bit columns).
OFFSET_MAX = 2 ** 31 - 1


@dataclass
class AppState:
    settings: object
    store: object
    manager: object
    jobs: object
    operator_token: str
    studies: object = None  # server.services.study_jobs.StudyService
    read_cache: object = None  # server.api.read_cache.ReadCache (the hot reads' JSON)
    # Where an operator finds the token: "environment" (ROLLRACE_OPERATOR_TOKEN, the settings) or
    # "printed" (made at start-up and printed to the server's stderr).
    token_source: str = "environment"
    heavy: object = None  # server.services.heavy.HeavyWork (reports, comparisons, deliveries)

    def __post_init__(self) -> None:
        if self.read_cache is None:
            from server.api.read_cache import ReadCache

            self.read_cache = ReadCache()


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
