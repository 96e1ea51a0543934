"""`rollrace` command line. Each command group lives in its own module of this package."""

from __future__ import annotations

import typer
from typer.core import TyperOption

_display_type_rich = TyperOption.display_type_rich


def _flag_shows_no_type(self, ctx):
    # Typer 0.29 prints a type beside every option, flags too ("--json <bool>", "--help <bool>"),
    # which reads as if they took a value. A flag takes none: no type column for it.
    return None if self.is_flag else _display_type_rich(self, ctx)


TyperOption.display_type_rich = _flag_shows_no_type

app = typer.Typer(
    help="rollrace: race a wheeled quadruped with active roll control (raceline, MPC, laps).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


@app.callback()
def _main() -> None:
    """rollrace: race a wheeled quadruped with active roll control."""


COMMANDS = ("raceline", "track", "run", "compare", "experiment", "model", "robot", "report", "serve", "bench", "demo", "policy", "identify", "calibrate", "study", "params", "onboard")


def _register() -> None:
    # Each module owns its commands and keeps its heavy imports inside them, so `rollrace
    # --help` stays fast. A module that fails to import is a bug: let it raise.
    import importlib

    for name in COMMANDS:
        importlib.import_module(f"rollrace.cli.{name}").register(app)


_register()
