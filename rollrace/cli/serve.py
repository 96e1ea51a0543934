"""`rollrace serve`: the mission-control server (API, live telemetry, reports)."""

from __future__ import annotations

import errno
import socket

import typer

from rollrace.cli.common import fail

# On SIGTERM, requests in flight get this long to finish [s]; then they are cancelled and the
# services stop (the heavy workers terminated whatever they render, the runs stopped). Without
# it uvicorn waits for every request: 30 pending PDF renders held the server for a minute, and
# the bound is 10 s (issue 20; tests/test_shutdown.py).
SHUTDOWN_GRACE_S = 2
FOXGLOVE_PORT = 8765  # Foxglove's own default for its WebSocket protocol


def port_taken(host: str, port: int) -> str | None:
    """Why `port` on `host` cannot be listened on (taken, or not ours to take), or None. Checked
    before the server starts, so a taken port is one line and not a start-up traceback."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError as exc:
            return "it is taken" if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc)
    return None


def register(app: typer.Typer) -> None:
    @app.command("serve")
    def serve(
        host: str = typer.Option(None, "--host", help="Bind address (default 127.0.0.1, or ROLLRACE_HOST)."),
        port: int = typer.Option(None, "--port", min=1, max=65535, help="Port (default 8000, or ROLLRACE_PORT)."),
        access_log: bool = typer.Option(False, "--access-log/--no-access-log",
                                        help="Log every HTTP request (off: a polling dashboard makes hundreds a second)."),
        foxglove: bool = typer.Option(False, "--foxglove/--no-foxglove",
                                      help="Also serve the live run on Foxglove's WebSocket protocol (ws://HOST:FOXGLOVE_PORT)."),
        foxglove_port: int = typer.Option(FOXGLOVE_PORT, "--foxglove-port", min=1, max=65535,
                                          help="Port of the Foxglove WebSocket server (with --foxglove)."),
    ) -> None:
        """Start the server on the database in DATABASE_URL (default sqlite:///data/rollrace.db)."""
        import uvicorn

        from rollrace.app import create_app
        from server.settings import get_settings

        settings = get_settings()
        host = host or settings.host
        port = port or settings.port
        if foxglove:
            if foxglove_port == port:
                fail(f"--foxglove-port {foxglove_port} is the HTTP server's port: pick another")
            why = port_taken(host, foxglove_port)
            if why:
                fail(f"cannot serve Foxglove on {host}:{foxglove_port}: {why} (pick another with --foxglove-port)")
        from server.db.engine import mask_url  # the password never reaches a terminal or a log

        typer.echo(f"rollrace: serving on http://{host}:{port} (API docs at /docs), "
                   f"database {mask_url(settings.database_url)}", err=True)
        if foxglove:
            typer.echo(f"rollrace: the live run on Foxglove's WebSocket protocol at ws://{host}:{foxglove_port} "
                       f"(Foxglove: Open connection, Foxglove WebSocket; layout: /api/foxglove/layout.json)", err=True)
        uvicorn.run(create_app(settings, foxglove_port=foxglove_port if foxglove else None, foxglove_host=host),
                    host=host, port=port, log_level="info", access_log=access_log,
                    timeout_graceful_shutdown=SHUTDOWN_GRACE_S)
