"""The store's engine and its unit of work: `transaction()`, one session and one transaction,
committed on success and rolled back on any error, with the database's errors read as the
services' (`Unavailable`, `InvalidInput`); and the write generations that the API's read cache
checks (server.api.read_cache).

`StoreBase` is the base of the store's parts (tracks, runs, samples: each a mixin on it) and of
`server.db.store.Store`, which joins them. Code beside the store (studies, benchmarks) writes in
one transaction with `with store.transaction() as s:`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

from sqlalchemy import event
from sqlalchemy.engine import URL
from sqlalchemy.exc import DBAPIError, IntegrityError, InterfaceError, OperationalError, StatementError
from sqlalchemy.orm import Session, sessionmaker

from server.db.engine import make_engine, mask_url, normalize_url
from server.db.migrate import upgrade
from server.db.models import OutOfRange
from server.db.rows import one_line
from server.errors import InvalidInput, ServiceError, Unavailable

# Set in a session's `info` by a write the engine's events do not see (PostgreSQL's COPY).
UNSEEN_WRITE = "rollrace_unseen_write"


class StoreBase:
    """An engine on a database (SQLite or PostgreSQL, by URL), migrated to head unless told not to."""

    def __init__(self, url: str | URL | None = None, *, migrate: bool = True, echo: bool = False):
        if url is None:
            from server.settings import get_settings

            url = get_settings().database_url
        self.url: URL = normalize_url(url)
        self.engine = make_engine(self.url, echo=echo)
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        # Bumped by every INSERT, UPDATE or DELETE this engine sends (and by the sample writes,
        # which PostgreSQL's COPY sends past the engine): a read cached at one generation is
        # what the database held then (server.api.read_cache). Writes by another process are
        # not seen here; the cache's age limit bounds those.
        self.generation = 0
        self._uncounted = threading.local()  # set around a write no read shows (heartbeats)
        self._run_generation: dict[int, int] = {}  # per run: its laps' and samples' writes
        event.listen(self.engine, "after_cursor_execute", self._count_write)
        if migrate:
            try:
                upgrade(self.engine)  # a fresh database gets the schema; an old one, new migrations
            except (OperationalError, InterfaceError) as exc:
                self.engine.dispose()
                raise Unavailable(f"database {mask_url(self.url)} unavailable: {one_line(exc)}") from exc

    def run_generation(self, run_id: int) -> int:
        """Bumped after each commit that changes run_id's laps or samples (or deletes it): the
        generation of that run's cached laps and samples, which another run's writes leave alone."""
        return self._run_generation.get(run_id, 0)

    def _run_written(self, run_id: int) -> None:
        self._run_generation[run_id] = self._run_generation.get(run_id, 0) + 1

    def _count_write(self, conn, cursor, statement: str, params, context, executemany) -> None:
        if statement.lstrip()[:6].upper() in ("INSERT", "UPDATE", "DELETE") and not getattr(self._uncounted, "on", False):
            self.generation += 1

    @property
    def dialect(self) -> str:
        return self.engine.dialect.name

    def close(self) -> None:
        self.engine.dispose()

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}({mask_url(self.url)!r})"

    @contextmanager
    def transaction(self) -> Iterator[Session]:
        """One session, one transaction: committed on success, rolled back on any error (raised
        as a ServiceError: Unavailable when the database is unreachable, InvalidInput when it
        refuses the write; the IntegrityError stays the exception's __cause__)."""
        g0 = self.generation
        try:
            with self._sessions.begin() as session:
                yield session
            if self.generation != g0 or session.info.get(UNSEEN_WRITE):
                # it wrote: once more after the commit, so a read cached between a write and
                # its commit is never served
                self.generation += 1
        except ServiceError:
            raise
        except (OperationalError, InterfaceError) as exc:
            raise Unavailable(f"database error: {one_line(exc)}") from exc
        except IntegrityError as exc:
            raise InvalidInput(f"rejected by the database: {one_line(exc)}") from exc
        except (DBAPIError, StatementError) as exc:
            if isinstance(getattr(exc, "orig", None), OutOfRange):  # an id or seed beyond its column
                raise InvalidInput(str(exc.orig)) from exc
            raise InvalidInput(f"database error: {one_line(exc)}") from exc
