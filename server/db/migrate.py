"""Alembic, run from code: no alembic.ini, the script directory is `server/db/migrations`.

    upgrade(url_or_engine)   # apply every migration up to head (a no-op when up to date)
    current(url_or_engine)   # the applied revision, or None on an empty database

A new migration after a model change (then review the file it writes):

    from alembic import command
    from server.db.migrate import alembic_config
    command.revision(alembic_config("sqlite:///data/rollrace.db"), "what changed", autogenerate=True)
"""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Connection, Engine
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
        with migrating(engine) as connection:
            cfg.attributes["connection"] = connection  # env.py runs on this connection
            command.upgrade(cfg, revision)
    finally:
        if engine is not target:
            engine.dispose()


@contextmanager
def migrating(engine: Engine):
    """A connection for migrations, in one transaction: SQLite's foreign keys off meanwhile, and
    checked at the end (a row that points at nothing fails the whole upgrade)."""
    with engine.connect() as connection, _foreign_keys_off(connection):
        with connection.begin():
            yield connection
            _check_foreign_keys(connection)


@contextmanager
def _foreign_keys_off(connection: Connection):
    """SQLite's foreign keys off while migrations copy tables (and back on after). A batch
    migration rebuilds a table as copy, drop, rename; with foreign keys on, the drop is an
    implicit DELETE whose ON DELETE CASCADE empties the tables that point at it: upgrading a
    database at 0003 to 0004 lost every lap and sample. The pragma only changes outside a
    transaction. Other databases: nothing to do."""
    sqlite = connection.dialect.name == "sqlite"
    if sqlite:
        connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
        connection.commit()
    try:
        yield connection
    finally:
        if sqlite:
            connection.rollback()  # nothing left open: the pragma applies
            connection.exec_driver_sql("PRAGMA foreign_keys=ON")
            connection.commit()


def _check_foreign_keys(connection: Connection) -> None:
    """Inside the migration's transaction: a row that points at nothing fails it (rolled back)."""
    if connection.dialect.name == "sqlite":
        bad = connection.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
        if bad:
            raise RuntimeError(f"a migration left {len(bad)} rows pointing at nothing (first: {tuple(bad[0])})")


def current(target: str | URL | Engine) -> str | None:
    engine = target if isinstance(target, Engine) else make_engine(target)
    try:
        with engine.connect() as connection:
            return MigrationContext.configure(connection).get_current_revision()
    finally:
        if engine is not target:
            engine.dispose()
