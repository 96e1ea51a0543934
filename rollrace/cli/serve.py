"""`rollrace serve`: the mission-control server (API, live telemetry, reports)."""

from __future__ import annotations

import typer

# On SIGTERM, requests in flight get this long to finish [s]; then they are cancelled and the
# services stop (the heavy workers terminated whatever they render, the runs stopped). Without
# it uvicorn waits for every request: 30 pending PDF renders held the server for a minute, and
# the bound is 10 s (issue 20; tests/test_shutdown.py).
SHUTDOWN_GRACE_S = 2


def register(app: typer.Typer) -> None:
    @app.command("serve")
    def serve(
        host: str = typer.Option(None, "--host", help="Bind address (default 127.0.0.1, or ROLLRACE_HOST)."),
        port: int = typer.Option(None, "--port", min=1, max=65535, help="Port (default 8000, or ROLLRACE_PORT)."),
        access_log: bool = typer.Option(False, "--access-log/--no-access-log",
                                        help="Log every HTTP request (off: a polling dashboard makes hundreds a second)."),
    ) -> None:
        """Start the server on the database in DATABASE_URL (default sqlite:///data/rollrace.db)."""
        import uvicorn

        from rollrace.app import create_app
        from server.settings import get_settings

        settings = get_settings()
        host = host or settings.host
        port = port or settings.port
        from server.db.engine import mask_url  # the password never reaches a terminal or a log

        typer.echo(f"rollrace: serving on http://{host}:{port} (API docs at /docs), "
                   f"database {mask_url(settings.database_url)}", err=True)
        uvicorn.run(create_app(settings), host=host, port=port, log_level="info", access_log=access_log,
                    timeout_graceful_shutdown=SHUTDOWN_GRACE_S)
