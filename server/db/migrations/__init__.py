"""Alembic migrations of the rollrace schema (run them with server.db.migrate.upgrade)."""
