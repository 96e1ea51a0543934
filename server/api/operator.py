"""The operator token, from the pages' side: where to find it, and whether a typed one is right.

A page that keeps a token in the browser checks it here when the user saves it, so a wrong token
is refused at once instead of at the first start or stop.
"""

from __future__ import annotations

from fastapi import APIRouter, Depends

from server.api.deps import AppState, require_operator, state, token_hint
from server.services.schemas import TokenInfo, TokenOk

router = APIRouter(prefix="/api/operator", tags=["operator"])


@router.get("")
async def token_info(st: AppState = Depends(state)) -> TokenInfo:
    """Where the operator token comes from (never the token): {"source", "hint"}."""
    return TokenInfo(source=st.token_source, hint=token_hint(st))


@router.post("/check", dependencies=[Depends(require_operator)])
async def check_token() -> TokenOk:
    """200 with {"ok": true} for the right token (Authorization: Bearer <token>), else 401."""
    return TokenOk(ok=True)
