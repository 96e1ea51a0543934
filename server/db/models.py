"""SQLAlchemy 2.0 models: tracks, racelines, runs, laps and 50 Hz telemetry samples.

The same schema runs on SQLite and PostgreSQL: JSON columns are `JSON` (JSONB on
PostgreSQL), timestamps are timezone-aware UTC (`UTCDateTime`), floats are double precision.
The migration `migrations/versions/0001_initial.py` creates exactly these tables; the tests
check that autogenerate finds no difference between the two.

Deletion rules (enforced by the database, foreign keys ON for SQLite too):
  track -> racelines: CASCADE;  track -> runs: RESTRICT (delete the runs first);
  run -> laps, samples, tags: CASCADE;  study -> runs: RESTRICT.
"""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any

import controller.laps as _laps
import controller.telemetry as _telemetry
from sqlalchemy import (
    JSON,
    BigInteger,
    Boolean,
    CheckConstraint,
    DateTime,
    Double,
    ForeignKey,
    Index,
    Integer,
    MetaData,
    String,
    Text,
    UniqueConstraint,
)
from sqlalchemy.dialects import postgresql
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column
from sqlalchemy.types import TypeDecorator

# Run states; the last four are terminal (a run in one never changes again).
RUN_STATUSES: tuple[str, ...] = ("queued", "running", "completed", "stopped", "aborted", "failed")
ACTIVE_STATUSES: tuple[str, ...] = RUN_STATUSES[:2]
TERMINAL_STATUSES: tuple[str, ...] = RUN_STATUSES[2:]

# One source of truth: the controller defines the per-lap metrics (the paper's results table)
# and the telemetry columns; the tables below are built from them. The migration spells
# them out, and a test checks that it matches these models.
LAP_METRICS: tuple[str, ...] = tuple(row[0] for row in _laps.SAMPLE_METRICS)
SAMPLE_COLUMNS: tuple[str, ...] = tuple(_telemetry.SAMPLE_COLUMNS)
# Per-wheel normal loads [N]; NULL where the plant has none (bicycle).
WHEEL_COLUMNS: tuple[str, ...] = tuple(_telemetry.WHEEL_COLUMNS)

# Deterministic constraint names, so migrations name things the same on every backend.
NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

# JSON on SQLite, JSONB on PostgreSQL.
JSONType = JSON().with_variant(postgresql.JSONB(), "postgresql")
# A 64-bit key that is still SQLite's auto-incrementing rowid (INTEGER PRIMARY KEY).
BigIntId = BigInteger().with_variant(Integer(), "sqlite")


class UTCDateTime(TypeDecorator[datetime]):
    """Timezone-aware UTC datetimes on every backend.

    PostgreSQL stores `timestamptz`; SQLite stores naive text, so values are converted to UTC
    before writing and get their UTC tzinfo back on reading. Naive values are refused.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime; use an aware UTC datetime")
        value = value.astimezone(timezone.utc)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value: datetime | None, dialect: Any) -> datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            return value.replace(tzinfo=timezone.utc)
        return value.astimezone(timezone.utc)


class OutOfRange(ValueError):
    """An integer the column cannot hold: refused before the driver sees it, so SQLite
    (which would raise OverflowError beyond 2^63) and PostgreSQL (int4) answer alike."""


class CheckedInteger(TypeDecorator[int]):
    """INTEGER (32 bits, as PostgreSQL's `integer`), range-checked on bind."""

    impl = Integer
    cache_ok = True
    bits = 32

    def process_bind_param(self, value: Any, dialect: Any) -> Any:
        if isinstance(value, int) and not -(2 ** (self.bits - 1)) <= value < 2 ** (self.bits - 1):
            raise OutOfRange(f"{value} does not fit a {self.bits}-bit integer column (at most "
                             f"{2 ** (self.bits - 1) - 1}): no such id, or a number out of range")
        return value


class CheckedBigInteger(CheckedInteger):
    """BIGINT (64 bits), range-checked on bind."""

    impl = BigInteger
    cache_ok = True
    bits = 64


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Track(Base):
    """A closed track: the track JSON as in tracks/ (`segments` or `points`, `width_m`, ...)."""

    __tablename__ = "tracks"
    __table_args__ = {"sqlite_autoincrement": True}  # a deleted track's id is never given again (0006)

    id: Mapped[int] = mapped_column(CheckedInteger, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    data: Mapped[dict[str, Any]] = mapped_column(JSONType)
    # Tracks with runs are immutable: an edit of their geometry is a new track, version + 1,
    # whose parent is the edited one (migration 0003). A first version has no parent.
    version: Mapped[int] = mapped_column(CheckedInteger, default=1, server_default="1")
    parent_id: Mapped[int | None] = mapped_column(ForeignKey("tracks.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)


class Raceline(Base):
    """A track's raceline (one per track; saving a new one replaces it)."""

    __tablename__ = "racelines"

    id: Mapped[int] = mapped_column(CheckedInteger, primary_key=True)
    track_id: Mapped[int] = mapped_column(CheckedInteger, ForeignKey("tracks.id", ondelete="CASCADE"), unique=True)
    # The raceline JSON: s, x, y, psi, v, kappa, t, ... (controller.raceline.files).
    data: Mapped[dict[str, Any]] = mapped_column(JSONType)
    lap_time_s: Mapped[float | None] = mapped_column(Double)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Study(Base):
    """A parameter study (`rollrace study`): its spec, and its runs by point (migration 0004)."""

    __tablename__ = "studies"

    id: Mapped[int] = mapped_column(CheckedInteger, primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)  # the same name resumes the study
    spec: Mapped[dict[str, Any]] = mapped_column(JSONType)  # controller.study.StudySpec.as_dict
    n_points: Mapped[int] = mapped_column(CheckedInteger)
    status: Mapped[str] = mapped_column(String(16), default="running")  # running | completed | incomplete | stopped
    reason: Mapped[str | None] = mapped_column(Text)  # why it ended when it did not complete (migration 0007)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow, onupdate=utcnow)


class Run(Base):
    """One experiment: a plant driven around a track with roll control ON or OFF."""

    __tablename__ = "runs"
    __table_args__ = (
        CheckConstraint(
            "status IN (" + ", ".join(f"'{s}'" for s in RUN_STATUSES) + ")",
            name="status",
        ),
        Index("ix_runs_track_id_created_at", "track_id", "created_at"),
        Index("ix_runs_status", "status"),
        # At most one run per study point: a retried or resumed study never stores a point twice.
        UniqueConstraint("study_id", "study_point"),
        {"sqlite_autoincrement": True},  # a deleted run's id is never given again (migration 0006)
    )

    id: Mapped[int] = mapped_column(CheckedInteger, primary_key=True)
    track_id: Mapped[int] = mapped_column(CheckedInteger, ForeignKey("tracks.id", ondelete="RESTRICT"))
    plant: Mapped[str] = mapped_column(String(50))
    roll: Mapped[bool] = mapped_column(Boolean)
    laps_requested: Mapped[int] = mapped_column(CheckedInteger)
    # The column keeps migration 0001's name; Python and JSON spell it like the parameter.
    v_max: Mapped[float | None] = mapped_column("vmax", Double)
    seed: Mapped[int | None] = mapped_column(CheckedBigInteger)
    params: Mapped[dict[str, Any]] = mapped_column(JSONType)  # the exact parameters used
    code_version: Mapped[str] = mapped_column(String(100))
    realtime: Mapped[bool] = mapped_column(Boolean, default=False)
    status: Mapped[str] = mapped_column(String(16), default="queued")
    error: Mapped[str | None] = mapped_column(Text)
    notes: Mapped[str] = mapped_column(Text, default="")
    # "host:pid" of the process that created the run: abort_stale_runs spares live local owners.
    owner: Mapped[str | None] = mapped_column(String(300))
    # The owner's last sign of life while the run is active (migration 0002).
    heartbeat_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime)
    summary: Mapped[dict[str, Any] | None] = mapped_column(JSONType)  # controller.laps.summarize
    # A study's run: its study and its point's key (controller.study.Point.key); NULL otherwise.
    study_id: Mapped[int | None] = mapped_column(CheckedInteger, ForeignKey("studies.id", ondelete="RESTRICT"))
    study_point: Mapped[str | None] = mapped_column(String(64))


# A run's tags (migration 0005): short labels an operator filters the runs by.
TAG_MAX_LEN = 40
TAGS_MAX = 20


class RunTag(Base):
    """One tag of a run; a row per (run, tag), so "runs having every one of these tags" is an
    indexed lookup per tag on both backends (no JSON operators, which differ between them)."""

    __tablename__ = "run_tags"
    __table_args__ = (Index("ix_run_tags_tag", "tag"),)

    run_id: Mapped[int] = mapped_column(CheckedInteger, ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    tag: Mapped[str] = mapped_column(String(TAG_MAX_LEN), primary_key=True)


class Lap(Base):
    """One completed lap and its metrics (controller.laps.lap_table row)."""

    __tablename__ = "laps"
    __table_args__ = (UniqueConstraint("run_id", "lap"),)

    id: Mapped[int] = mapped_column(CheckedInteger, primary_key=True)
    run_id: Mapped[int] = mapped_column(CheckedInteger, ForeignKey("runs.id", ondelete="CASCADE"))
    lap: Mapped[int] = mapped_column(CheckedInteger)  # 1-based
    time_s: Mapped[float] = mapped_column(Double)
    mean_speed_mps: Mapped[float | None] = mapped_column(Double)
    peak_speed_mps: Mapped[float | None] = mapped_column(Double)
    mean_lateral_accel_mps2: Mapped[float | None] = mapped_column(Double)
    peak_lateral_accel_mps2: Mapped[float | None] = mapped_column(Double)
    mean_abs_cte_m: Mapped[float | None] = mapped_column(Double)
    peak_abs_cte_m: Mapped[float | None] = mapped_column(Double)
    mean_abs_ltr: Mapped[float | None] = mapped_column(Double)
    peak_abs_ltr: Mapped[float | None] = mapped_column(Double)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)


class Sample(Base):
    """One 50 Hz telemetry sample. `lap` is the lap it belongs to (the lap in progress for the
    tail of a run saved with Store.add_samples, which has no Lap row)."""

    __tablename__ = "samples"
    __table_args__ = (Index("ix_samples_run_id_lap_t", "run_id", "lap", "t"),)

    id: Mapped[int] = mapped_column(BigIntId, primary_key=True)
    run_id: Mapped[int] = mapped_column(CheckedInteger, ForeignKey("runs.id", ondelete="CASCADE"))
    lap: Mapped[int] = mapped_column(CheckedInteger)
    t: Mapped[float] = mapped_column(Double)  # run time [s]
    x: Mapped[float] = mapped_column(Double)
    y: Mapped[float] = mapped_column(Double)
    psi: Mapped[float] = mapped_column(Double)
    psi_dot: Mapped[float] = mapped_column(Double)
    theta: Mapped[float] = mapped_column(Double)
    theta_dot: Mapped[float] = mapped_column(Double)
    v: Mapped[float] = mapped_column(Double)
    beta: Mapped[float] = mapped_column(Double)
    a_y: Mapped[float] = mapped_column(Double)
    ltr: Mapped[float] = mapped_column(Double)
    theta_star: Mapped[float] = mapped_column(Double)  # -v psi_dot / g, the roll equilibrium
    progress_m: Mapped[float] = mapped_column(Double)
    cte: Mapped[float] = mapped_column(Double)
    a_x_cmd: Mapped[float] = mapped_column(Double)
    m_psi_cmd: Mapped[float] = mapped_column(Double)
    m_theta_cmd: Mapped[float] = mapped_column(Double)
    lean_target: Mapped[float] = mapped_column(Double)
    solve_ms: Mapped[float] = mapped_column(Double)
    load_fr: Mapped[float | None] = mapped_column(Double)
    load_fl: Mapped[float | None] = mapped_column(Double)
    load_rr: Mapped[float | None] = mapped_column(Double)
    load_rl: Mapped[float | None] = mapped_column(Double)
