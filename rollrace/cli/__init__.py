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


COMMANDS = ("raceline", "track", "run", "compare", "experiment", "model", "robot", "report", "serve", "bench", "demo", "policy", "identify", "calibrate", "study")


def _register() -> None:
    # Each module owns its commands and keeps its heavy imports inside them, so `rollrace
    # --help` stays fast. A module that fails to import is a bug: let it raise.
    import importlib

    for name in COMMANDS:
        importlib.import_module(f"rollrace.cli.{name}").register(app)


_register()
