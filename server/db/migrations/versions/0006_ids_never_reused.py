"""SQLite ids are never given again: `runs` and `tracks` with AUTOINCREMENT.

Without it SQLite hands out max(id) + 1, so deleting the newest run gave its id to the next
run (a stored link or report to "run 7" then named another run). The tables are copied with
AUTOINCREMENT (foreign keys off meanwhile: server.db.migrate); the copy records the largest id
so far as SQLite's sequence. PostgreSQL's sequences never go back: nothing to do there.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-24
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0006"
down_revision: str | None = "0005"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TABLES = ("tracks", "runs")


def _recreate(autoincrement: bool) -> None:
    if op.get_bind().dialect.name != "sqlite":
        return
    for table in TABLES:
        with op.batch_alter_table(table, recreate="always", table_kwargs={"sqlite_autoincrement": autoincrement}):
            pass


def upgrade() -> None:
    _recreate(True)


def downgrade() -> None:
    _recreate(False)
