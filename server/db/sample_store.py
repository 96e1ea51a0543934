"""The store's laps and samples (a part of `server.db.store.Store`, which mixes it in): a lap
is written with all of its samples in one transaction; the tail of a run (the lap in progress
when it ended) is written without a lap row. `insert_samples` is the bulk writer that the
store and the study runs (server.db.studies) share, inside a caller's transaction.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from sqlalchemy import insert, select
from sqlalchemy.exc import DBAPIError, IntegrityError
from sqlalchemy.orm import Session

from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from server.db.models import Lap, Run, Sample
from server.db.rows import lap_dict, lap_values, sample_columns
from server.db.unit_of_work import UNSEEN_WRITE, StoreBase
from server.errors import Conflict, InvalidInput, NotFound

# What get_samples returns by default, in this order.
SAMPLE_OUTPUT_COLUMNS: tuple[str, ...] = ("lap", *SAMPLE_COLUMNS, *WHEEL_COLUMNS)
_SAMPLE_TABLE = Sample.__table__


def insert_samples(s: Session, run_id: int, lap: int, columns: dict[str, list[float | None]], n: int) -> None:
    """Bulk insert of n samples (`columns` as `server.db.rows.sample_columns` makes them) in the
    session's transaction (one of `StoreBase.transaction()`): COPY on PostgreSQL, executemany
    elsewhere."""
    if n == 0:
        return
    names = list(columns)
    conn = s.connection()
    if conn.dialect.name == "postgresql" and conn.dialect.driver == "psycopg":
        # COPY: ~1.6x the rate of psycopg's pipelined executemany on 400-row laps.
        table = conn.dialect.identifier_preparer.format_table(_SAMPLE_TABLE)
        cols = ", ".join(conn.dialect.identifier_preparer.quote(c) for c in ("run_id", "lap", *names))
        statement = f"COPY {table} ({cols}) FROM STDIN"
        cursor = conn.connection.driver_connection.cursor()
        try:
            with cursor.copy(statement) as copy:
                for vals in zip(*columns.values()):
                    copy.write_row((run_id, lap, *vals))
        except conn.dialect.loaded_dbapi.Error as exc:  # as SQLAlchemy would wrap it (IntegrityError, ...)
            raise DBAPIError.instance(statement, None, exc, conn.dialect.loaded_dbapi.Error) from exc
        finally:
            cursor.close()
        s.info[UNSEEN_WRITE] = True  # COPY bypasses the engine's events: the commit counts it
        return
    mark = {"qmark": "?", "format": "%s", "pyformat": "%s"}.get(conn.dialect.paramstyle)
    if mark is None:
        s.execute(insert(_SAMPLE_TABLE), [dict(zip(names, vals), run_id=run_id, lap=lap)
                                          for vals in zip(*columns.values())])
        return
    # The driver's executemany on plain tuples: SQLAlchemy's per-row parameter processing was
    # ~40 % of a lap's write (the engine's cursor events, which count writes, still run).
    prep = conn.dialect.identifier_preparer
    cols = ", ".join(prep.quote(c) for c in ("run_id", "lap", *names))
    statement = (f"INSERT INTO {prep.format_table(_SAMPLE_TABLE)} ({cols}) "
                 f"VALUES ({', '.join([mark] * (len(names) + 2))})")
    conn.exec_driver_sql(statement, [(run_id, lap, *vals) for vals in zip(*columns.values())])


class SampleStore(StoreBase):
    def add_lap(self, run_id: int, lap: Mapping[str, Any], samples: Mapping[str, Sequence[Any]]) -> dict[str, Any]:
        """Commit one completed lap and all of its samples in one transaction (all or nothing).

        `lap`: a controller.laps.lap_table row (lap, time_s, the metrics; a missing metric is
        NULL); `samples`: column -> values, the controller.loop.SAMPLE_COLUMNS, plus the
        WHEEL_COLUMNS where the plant has them. Returns the stored lap.
        """
        values = lap_values(lap)
        columns, n = sample_columns(samples)
        with self.transaction() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            row = Lap(run_id=run_id, **values)
            s.add(row)
            try:
                s.flush()
            except IntegrityError as exc:
                raise Conflict(f"run {run_id} already has lap {values['lap']}") from exc
            insert_samples(s, run_id, values["lap"], columns, n)
            out = lap_dict(row)
        self._run_written(run_id)
        return out

    def add_samples(self, run_id: int, lap: int, samples: Mapping[str, Sequence[Any]]) -> int:
        """Save samples of a lap that did not complete (the tail of a run); returns how many."""
        if isinstance(lap, bool) or not isinstance(lap, int) or lap < 0:
            raise InvalidInput(f"lap number must be a non-negative integer, got {lap!r}")
        columns, n = sample_columns(samples)
        with self.transaction() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            if s.scalar(select(Lap.id).where(Lap.run_id == run_id, Lap.lap == lap)) is not None:
                raise Conflict(f"run {run_id} lap {lap} is complete; its samples came with it")
            insert_samples(s, run_id, lap, columns, n)
        self._run_written(run_id)
        return n

    def get_laps(self, run_id: int, out_lap: bool = False) -> list[dict[str, Any]]:
        """The run's timed laps (1, 2, ...); with out_lap, its untimed out-lap (lap 0) first."""
        with self.transaction() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            q = select(Lap).where(Lap.run_id == run_id, Lap.lap >= (0 if out_lap else 1)).order_by(Lap.lap)
            return [lap_dict(lap) for lap in s.scalars(q)]

    def get_samples(
        self,
        run_id: int,
        lap: int | None = None,
        columns: Sequence[str] | None = None,
    ) -> dict[str, list]:
        """Telemetry as columns (lists) ordered by lap and t; all laps when `lap` is None."""
        names = list(SAMPLE_OUTPUT_COLUMNS if columns is None else columns)
        unknown = [c for c in names if c not in SAMPLE_OUTPUT_COLUMNS]
        if unknown or not names:
            raise InvalidInput(
                f"unknown sample column(s): {', '.join(map(str, unknown))}" if unknown else "no columns requested"
            )
        table = _SAMPLE_TABLE
        q = select(*(table.c[c] for c in names)).where(table.c.run_id == run_id)
        if lap is not None:
            q = q.where(table.c.lap == lap)
        q = q.order_by(table.c.lap, table.c.t)
        with self.transaction() as s:
            if s.get(Run, run_id) is None:
                raise NotFound(f"no run {run_id}")
            rows = s.execute(q).all()
        if not rows:
            return {c: [] for c in names}
        return {c: list(col) for c, col in zip(names, zip(*rows))}
