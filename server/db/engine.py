"""Engines for DATABASE_URL: SQLite (file, WAL, foreign keys ON, busy timeout) or PostgreSQL.

`postgresql://` and `postgres://` URLs (as docker and hosting services write them) run on
psycopg 3, the driver this project ships; SQLAlchemy's own default would be psycopg2.
"""

from __future__ import annotations

import json
from functools import partial
from pathlib import Path
from typing import Any

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import URL, make_url
from sqlalchemy.pool import StaticPool

SQLITE_BUSY_TIMEOUT_S = 30.0  # a writer waits this long for another writer's lock


def normalize_url(url: str | URL) -> URL:
    u = make_url(url)
    if u.drivername in ("postgresql", "postgres"):
        u = u.set(drivername="postgresql+psycopg")
    return u


def mask_url(url: str | URL) -> str:
    """The URL with its password replaced by ***, safe to log and to show (a URL that does not
    parse is not shown at all: it may hold a password where the parser did not find one)."""
    try:
        return normalize_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - ArgumentError, ValueError: anything unparsable
        return "<unparsable database URL>"


def is_sqlite_memory(u: URL) -> bool:
    return u.get_backend_name() == "sqlite" and u.database in (None, "", ":memory:")


def _sqlite_on_connect(dbapi_connection: Any, _record: Any, *, wal: bool) -> None:
    cur = dbapi_connection.cursor()
    try:
        if wal:
            cur.execute("PRAGMA journal_mode=WAL")  # readers never block the writer
        cur.execute("PRAGMA foreign_keys=ON")  # cascades and RESTRICT, as on PostgreSQL
        cur.execute(f"PRAGMA busy_timeout={int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
    finally:
        cur.close()


def make_engine(url: str | URL, *, echo: bool = False, connect_timeout_s: float | None = 10.0) -> Engine:
    """An engine for `url`; for a SQLite file, its parent directory is created."""
    u = normalize_url(url)
    # NaN and inf are not JSON: refuse them on both backends (PostgreSQL would, SQLite would not).
    kwargs: dict[str, Any] = {"echo": echo, "json_serializer": partial(json.dumps, allow_nan=False)}
    backend = u.get_backend_name()
    if backend == "sqlite":
        memory = is_sqlite_memory(u)
        kwargs["connect_args"] = {"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_S}
        if memory:
            # One shared connection, else every pooled connection is its own empty database.
            kwargs["poolclass"] = StaticPool
        elif not u.query.get("uri"):
            Path(u.database).expanduser().parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(u, **kwargs)
        event.listen(engine, "connect", partial(_sqlite_on_connect, wal=not memory))
        return engine
    if backend == "postgresql":
        kwargs["pool_pre_ping"] = True
        if connect_timeout_s is not None and "connect_timeout" not in u.query:
            kwargs["connect_args"] = {"connect_timeout": max(1, int(round(connect_timeout_s)))}
    return create_engine(u, **kwargs)
