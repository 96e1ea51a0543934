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


def state(request: Request) -> AppState:
    return request.app.state.rollrace


def require_operator(request: Request) -> None:
    """Start, stop and e-stop need `Authorization: Bearer <token>`; reads need nothing."""
    token = state(request).operator_token
    header = request.headers.get("authorization", "")
    scheme, _, given = header.partition(" ")
    if scheme.lower() != "bearer" or not given or not secrets.compare_digest(given.strip(), token):
        raise HTTPException(status_code=401, detail="operator token missing or wrong (Authorization: Bearer <token>)",
                            headers={"WWW-Authenticate": "Bearer"})
