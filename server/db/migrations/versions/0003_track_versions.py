"""Tracks with runs are immutable: an edit of their geometry is a new track, one version up,
whose parent is the edited track.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-19
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    with op.batch_alter_table("tracks") as batch:
        batch.add_column(sa.Column("version", sa.Integer(), nullable=False, server_default="1"))
        batch.add_column(sa.Column("parent_id", sa.Integer(), nullable=True))
        batch.create_foreign_key("fk_tracks_parent_id_tracks", "tracks", ["parent_id"], ["id"], ondelete="SET NULL")


def downgrade() -> None:
    with op.batch_alter_table("tracks") as batch:
        batch.drop_constraint("fk_tracks_parent_id_tracks", type_="foreignkey")
        batch.drop_column("parent_id")
        batch.drop_column("version")
