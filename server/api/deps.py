"""What the routes need, injected: the app's services and the operator check."""

from __future__ import annotations

import secrets
from dataclasses import dataclass

from fastapi import HTTPException, Request


@dataclass
class AppState:
    settings: object
    store: object
    manager: object
    jobs: object
    operator_token: str
    studies: object = None  # server.services.study_jobs.StudyService
    read_cache: object = None  # server.api.read_cache.ReadCache (the hot reads' JSON)

    def __post_init__(self) -> None:
        if self.read_cache is None:
            from server.api.read_cache import ReadCache

            self.read_cache = ReadCache()


def app_state(request: Request) -> AppState:
    return request.app.state.rollrace


async def state(request: Request) -> AppState:
    """The routes' dependency. Async on purpose: FastAPI runs a plain-def dependency on its thread
    pool, a thread hop on every request, even for an async route."""
    return request.app.state.rollrace


def token_matches(given: str | None, token: str | None) -> bool:
    """Whether `given` is the operator token; compared as bytes, so any header (non-ASCII
    included: Starlette decodes headers as Latin-1) is a plain mismatch, never an error."""
    if not token or not given:
        return False
    try:
        given_bytes = given.strip().encode("latin-1")
    except UnicodeEncodeError:  # not from a header: compare its UTF-8
        given_bytes = given.strip().encode("utf-8")
    return secrets.compare_digest(given_bytes, token.encode("utf-8"))


def require_operator(request: Request) -> None:
    """Writes (runs: start, stop, e-stop; tracks: create, update, delete, raceline jobs) need
    `Authorization: Bearer <token>`, the one operator token; reads need nothing."""
    token = app_state(request).operator_token
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not token_matches(given, token):
        raise HTTPException(status_code=401, detail="operator token missing or wrong (Authorization: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})
