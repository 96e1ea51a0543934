"""The one check of the operator token, for the API's `Authorization` header and the web UI's
token fields alike."""

from __future__ import annotations

import secrets


def token_matches(given: str | None, token: str | None) -> bool:
    """Whether `given` (what a request or a browser sent, surrounding blanks ignored) is the
    operator `token`; never when either is empty. Compared as bytes, so any text is a plain
    mismatch, never an error: a header arrives decoded as Latin-1 (Starlette), so its Latin-1
    bytes are what the client sent; typed text is compared as UTF-8."""
    if not token or not given:
        return False
    want = token.encode("utf-8")
    text = str(given).strip()
    sent = [text.encode("utf-8")]
    try:
        sent.append(text.encode("latin-1"))
    except UnicodeEncodeError:  # not from a header
        pass
    return any([secrets.compare_digest(b, want) for b in sent])  # a list: every form compared
