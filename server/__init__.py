"""rollrace server (FastAPI mission control): not built yet, see issue 4."""
