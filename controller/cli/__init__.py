"""`rollrace` command line. Each command group lives in its own module of this package."""

from __future__ import annotations

import typer

app = typer.Typer(
    help="rollrace: race a wheeled quadruped with active roll control (raceline, MPC, laps).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _main() -> None:
    """rollrace: race a wheeled quadruped with active roll control."""


def _register() -> None:
    # Imported here so `rollrace --help` stays fast and each module owns its commands.
    import importlib

    for name in ("raceline", "track", "run", "compare", "experiment", "model", "robot", "report", "serve", "bench", "demo"):
        try:
            module = importlib.import_module(f"controller.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"controller.cli.{name}":
                raise
            continue
        module.register(app)


_register()
