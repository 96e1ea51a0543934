"""Shared CLI plumbing: one-line errors with exit code 2, JSON output."""

from __future__ import annotations

import json
import sys
from typing import Any, NoReturn

import typer

EXIT_USAGE = 2


def fail(message: str) -> NoReturn:
    """Print a one-line error to stderr and exit 2 (bad input, never a traceback)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(EXIT_USAGE)


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, allow_nan=False) + "\n")


def read_json_file(path: str, what: str) -> Any:
    try:
        with open(path) as fh:
            return json.load(fh)
    except FileNotFoundError:
        fail(f"{what} file not found: {path}")
    except IsADirectoryError:
        fail(f"{what} path is a directory: {path}")
    except json.JSONDecodeError as exc:
        fail(f"{what} file {path} is not valid JSON: {exc.msg} (line {exc.lineno}, column {exc.colno})")
    except OSError as exc:
        fail(f"cannot read {what} file {path}: {exc.strerror}")
