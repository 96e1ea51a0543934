"""Initial schema: tracks, racelines, runs, laps, samples.

Revision ID: 0001
Revises:
Create Date: 2025-01-01

Written by hand from server/db/models.py; tests/test_store.py checks that autogenerate
finds no difference between this migration and the models on SQLite and PostgreSQL.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSON = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")
BIGINT_ID = sa.BigInteger().with_variant(sa.Integer(), "sqlite")
TS = sa.DateTime(timezone=True)
RUN_STATUSES = ("queued", "running", "completed", "stopped", "aborted", "failed")
SAMPLE_FLOATS = (
    "t", "x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta", "a_y", "ltr", "theta_star",
    "progress_m", "cte", "a_x_cmd", "m_psi_cmd", "m_theta_cmd", "lean_target", "solve_ms",
)  # fmt: skip
WHEEL_LOADS = ("load_fr", "load_fl", "load_rr", "load_rl")
LAP_METRICS = (
    "mean_speed_mps", "peak_speed_mps", "mean_lateral_accel_mps2", "peak_lateral_accel_mps2",
    "mean_abs_cte_m", "peak_abs_cte_m", "mean_abs_ltr", "peak_abs_ltr",
)  # fmt: skip


def upgrade() -> None:
    op.create_table(
        "tracks",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("name", sa.String(200), nullable=False),
        sa.Column("data", JSON, nullable=False),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("updated_at", TS, nullable=False),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_tracks")),
        sa.UniqueConstraint("name", name=op.f("uq_tracks_name")),
    )
    op.create_table(
        "racelines",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("track_id", sa.Integer(), nullable=False),
        sa.Column("data", JSON, nullable=False),
        sa.Column("lap_time_s", sa.Double(), nullable=True),
        sa.Column("created_at", TS, nullable=False),
        sa.ForeignKeyConstraint(["track_id"], ["tracks.id"], name=op.f("fk_racelines_track_id_tracks"),
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_racelines")),
        sa.UniqueConstraint("track_id", name=op.f("uq_racelines_track_id")),
    )
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("track_id", sa.Integer(), nullable=False),
        sa.Column("plant", sa.String(50), nullable=False),
        sa.Column("roll", sa.Boolean(), nullable=False),
        sa.Column("laps_requested", sa.Integer(), nullable=False),
        sa.Column("vmax", sa.Double(), nullable=True),
        sa.Column("seed", sa.BigInteger(), nullable=True),
        sa.Column("params", JSON, nullable=False),
        sa.Column("code_version", sa.String(100), nullable=False),
        sa.Column("realtime", sa.Boolean(), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("error", sa.Text(), nullable=True),
        sa.Column("notes", sa.Text(), nullable=False),
        sa.Column("owner", sa.String(300), nullable=True),
        sa.Column("created_at", TS, nullable=False),
        sa.Column("started_at", TS, nullable=True),
        sa.Column("finished_at", TS, nullable=True),
        sa.Column("summary", JSON, nullable=True),
        sa.CheckConstraint("status IN (" + ", ".join(f"'{s}'" for s in RUN_STATUSES) + ")",
                           name=op.f("ck_runs_status")),
        sa.ForeignKeyConstraint(["track_id"], ["tracks.id"], name=op.f("fk_runs_track_id_tracks"),
                                ondelete="RESTRICT"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_runs")),
    )
    op.create_index(op.f("ix_runs_track_id_created_at"), "runs", ["track_id", "created_at"])
    op.create_index(op.f("ix_runs_status"), "runs", ["status"])
    op.create_table(
        "laps",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("lap", sa.Integer(), nullable=False),
        sa.Column("time_s", sa.Double(), nullable=False),
        *(sa.Column(name, sa.Double(), nullable=True) for name in LAP_METRICS),
        sa.Column("created_at", TS, nullable=False),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name=op.f("fk_laps_run_id_runs"), ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_laps")),
        sa.UniqueConstraint("run_id", "lap", name=op.f("uq_laps_run_id_lap")),
    )
    op.create_table(
        "samples",
        sa.Column("id", BIGINT_ID, nullable=False),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("lap", sa.Integer(), nullable=False),
        *(sa.Column(name, sa.Double(), nullable=False) for name in SAMPLE_FLOATS),
        *(sa.Column(name, sa.Double(), nullable=True) for name in WHEEL_LOADS),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name=op.f("fk_samples_run_id_runs"), ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_samples")),
    )
    op.create_index(op.f("ix_samples_run_id_lap_t"), "samples", ["run_id", "lap", "t"])


def downgrade() -> None:
    op.drop_index(op.f("ix_samples_run_id_lap_t"), table_name="samples")
    op.drop_table("samples")
    op.drop_table("laps")
    op.drop_index(op.f("ix_runs_status"), table_name="runs")
    op.drop_index(op.f("ix_runs_track_id_created_at"), table_name="runs")
    op.drop_table("runs")
    op.drop_table("racelines")
    op.drop_table("tracks")
