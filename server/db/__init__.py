"""Persistence: SQLAlchemy 2.0 models, Alembic migrations and the `Store` the services use.

    from server.db import Store
    store = Store()            # DATABASE_URL (default sqlite:///data/rollrace.db), migrated to head
    store.abort_stale_runs()   # once, when the server starts
"""

from server.db.errors import NotFound, StoreConflict, StoreError, StoreUnavailable
from server.db.migrate import current, upgrade
from server.db.models import LAP_METRICS, RUN_STATUSES, SAMPLE_COLUMNS, TERMINAL_STATUSES, WHEEL_COLUMNS
from server.db.store import SAMPLE_OUTPUT_COLUMNS, STALE_RUN_ERROR, Store

__all__ = [
    "LAP_METRICS",
    "RUN_STATUSES",
    "SAMPLE_COLUMNS",
    "SAMPLE_OUTPUT_COLUMNS",
    "STALE_RUN_ERROR",
    "TERMINAL_STATUSES",
    "WHEEL_COLUMNS",
    "NotFound",
    "Store",
    "StoreConflict",
    "StoreError",
    "StoreUnavailable",
    "current",
    "upgrade",
]
