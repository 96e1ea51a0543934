"""Alembic, run from code: no alembic.ini, the script directory is `server/db/migrations`.

    upgrade(url_or_engine)   # apply every migration up to head (a no-op when up to date)
    current(url_or_engine)   # the applied revision, or None on an empty database

A new migration after a model change (then review the file it writes):

    from alembic import command
    from server.db.migrate import alembic_config
    command.revision(alembic_config("sqlite:///data/rollrace.db"), "what changed", autogenerate=True)
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine
from sqlalchemy.engine import URL

from server.db.engine import make_engine, normalize_url

SCRIPT_LOCATION = Path(__file__).resolve().parent / "migrations"


def alembic_config(url: str | URL | None = None) -> Config:
    cfg = Config()
    cfg.set_main_option("script_location", str(SCRIPT_LOCATION))
    if url is not None:
        # ConfigParser interpolates %, which URL-escaped passwords contain.
        rendered = normalize_url(url).render_as_string(hide_password=False)
        cfg.set_main_option("sqlalchemy.url", rendered.replace("%", "%%"))
    return cfg


def head() -> str:
    heads = ScriptDirectory.from_config(alembic_config()).get_heads()
    if len(heads) != 1:
        raise RuntimeError(f"migrations have {len(heads)} heads, expected 1: {heads}")
    return heads[0]


def upgrade(target: str | URL | Engine, revision: str = "head") -> None:
    """Apply migrations up to `revision` on a URL or an existing engine (in one transaction)."""
    engine = target if isinstance(target, Engine) else make_engine(target)
    try:
        cfg = alembic_config()
        with engine.begin() as connection:
            cfg.attributes["connection"] = connection  # env.py runs on this connection
            command.upgrade(cfg, revision)
    finally:
        if engine is not target:
            engine.dispose()


def current(target: str | URL | Engine) -> str | None:
    engine = target if isinstance(target, Engine) else make_engine(target)
    try:
        with engine.connect() as connection:
            return MigrationContext.configure(connection).get_current_revision()
    finally:
        if engine is not target:
            engine.dispose()
