"""`rollrace params limits|check`: every parameter's unit and range; check a parameter file."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rollrace.cli.common import fail, print_json


def limits(markdown: Annotated[bool, typer.Option("--markdown", help="The table as docs/parameters.md.")] = False,
           json: Annotated[bool, typer.Option("--json", help="Machine-readable output.")] = False) -> None:
    """Every numeric parameter's range, unit and source (and a run's safety range)."""
    from controller.params import limits as lim

    if markdown:
        typer.echo(lim.markdown(), nl=False)
    elif json:
        print_json(lim.table())
    else:
        for row in lim.table():
            run = f"  run {row['run_min']:g}..{row['run_max']:g}" if "run_min" in row else ""
            typer.echo(f"{row['name']:<40} {row['min']:>10g} .. {row['max']:<10g} {row['unit']:<10}{run}")


def check(path: Annotated[Path, typer.Argument(help="A TOML/JSON parameter file (as --params takes).")]) -> None:
    """Check a parameter file: its keys, its values' rules and ranges, and a run's safety ranges."""
    from controller.params import ParamsError, load_params
    from controller.run_inputs import check_run_params

    try:
        check_run_params(load_params(path))
    except ParamsError as exc:
        fail(str(exc))
    typer.echo(f"{path}: every parameter is inside its range")


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Parameters: their units and ranges; check a parameter file.", no_args_is_help=True)
    sub.command("limits")(limits)
    sub.command("check")(check)
    app.add_typer(sub, name="params")
