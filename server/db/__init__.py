"""Persistence: SQLAlchemy 2.0 models, Alembic migrations and the `Store` the services use.

    from server.db import Store
    store = Store()            # DATABASE_URL (default sqlite:///data/rollrace.db), migrated to head
    store.abort_stale_runs()   # once, when the server starts
"""

from server.errors import NotFound, Conflict, ServiceError, Unavailable
from server.db.migrate import current, upgrade
from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS
from server.db.models import LAP_METRICS, RUN_STATUSES, TERMINAL_STATUSES
from server.db.store import SAMPLE_OUTPUT_COLUMNS, STALE_QUEUED_ERROR, STALE_RUN_ERROR, Store

__all__ = [
    "LAP_METRICS",
    "RUN_STATUSES",
    "SAMPLE_COLUMNS",
    "SAMPLE_OUTPUT_COLUMNS",
    "STALE_QUEUED_ERROR",
    "STALE_RUN_ERROR",
    "TERMINAL_STATUSES",
    "WHEEL_COLUMNS",
    "NotFound",
    "Store",
    "Conflict",
    "ServiceError",
    "Unavailable",
    "current",
    "upgrade",
]
