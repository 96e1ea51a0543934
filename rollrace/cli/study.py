"""`rollrace study SPEC.toml`: a parameter study on Ray (rollrace.study), every run in the database."""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from typing import Optional

import typer

from rollrace.cli.common import fail, print_json


def register(app: typer.Typer) -> None:
    app.command("study")(study_cmd)


def _progress(total: int, skipped: int, quiet: bool):
    """(callback, context manager): a rich bar on stderr with done / failed / ETA."""
    from contextlib import nullcontext

    counts = {"done": 0, "failed": 0}
    if quiet or not sys.stderr.isatty():
        def on(kind: str, info: dict) -> None:
            counts[kind] += 1
            if not quiet and kind == "failed":
                typer.echo(f"failed: {info['label']}: {info['error']}", err=True)
        return on, nullcontext(), counts
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    bar = Progress(TextColumn("[bold]study"), BarColumn(), TextColumn("{task.completed}/{task.total} runs"),
                   TextColumn("done {task.fields[done]}, failed {task.fields[failed]}, skipped " + str(skipped)),
                   TextColumn("ETA"), TimeRemainingColumn(), TimeElapsedColumn(), console=Console(stderr=True))
    task = bar.add_task("study", total=total, done=0, failed=0)

    def on(kind: str, info: dict) -> None:
        counts[kind] += 1
        bar.update(task, advance=1, done=counts["done"], failed=counts["failed"])
        if kind == "failed":
            bar.console.print(f"failed: {info['label']}: {info['error']}")

    return on, bar, counts


def study_cmd(
    spec: Path = typer.Argument(..., help="Study spec (TOML): track, plants, roll, laps, seeds, the params and axes tables (README: Studies on Ray)."),
    address: Optional[str] = typer.Option(None, "--address", help="Ray cluster head (host:port); default "
                                                                  "RAY_ADDRESS, else a local Ray on this machine."),
    database_url: Optional[str] = typer.Option(None, "--database-url", help="Where runs are stored (default "
                                                                            "DATABASE_URL / ROLLRACE_DATABASE_URL, "
                                                                            "else sqlite:///data/rollrace.db); "
                                                                            "workers write to it."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="Parquet file (default "
                                                                         "data/studies/study-<id>-<name>.parquet)."),
    executor: str = typer.Option("ray", "--executor", help="ray (default), pool (a local process pool) or "
                                                           "sequential: the same tasks without Ray."),
    num_cpus: Optional[int] = typer.Option(None, "--num-cpus", min=1, help="CPUs of a local Ray (default: all)."),
    workers: int = typer.Option(2, "--workers", min=1, help="Processes of --executor pool."),
    max_retries: int = typer.Option(3, "--max-retries", min=0, help="Retries of a point whose worker or node died."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Check the spec and list its points; run nothing."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run every point of a study spec (grid x Monte-Carlo draws x seeds x roll x plants) on Ray.

    Resumable: run it again and only the points without a stored run are run.
    Every run lands in the lap database linked to its study; the result table
    goes to one Parquet file."""
    from controller.study import StudyError, expand, load_spec

    if dry_run:
        try:
            points = expand(load_spec(spec))
        except StudyError as exc:
            fail(str(exc))
        if as_json:
            print_json([{"key": p.key, **p.coords} for p in points])
        else:
            for p in points:
                typer.echo(p.label())
            typer.echo(f"{len(points)} runs")
        return
    from rollrace.study import prepare, run_study
    from server.errors import ServiceError
    from server.settings import get_settings

    url = database_url or get_settings().database_url
    try:
        prep = prepare(spec, url)
    except StudyError as exc:
        fail(str(exc))
    except ServiceError as exc:
        fail(str(exc))
    if not as_json:
        typer.echo(f"study {prep.spec.name!r} (id {prep.study['id']}): {len(prep.points)} runs, "
                   f"{prep.skipped} already stored, {len(prep.tasks)} to run", err=True)
    on, ctx, _ = _progress(len(prep.tasks), prep.skipped, as_json)
    try:
        # Ray prints cluster events (a node marked dead, ...) on stdout: with --json they go
        # to stderr, so stdout is the summary alone.
        with ctx, contextlib.redirect_stdout(sys.stderr if as_json else sys.stdout):
            summary = run_study(prep, executor, on, address=address, num_cpus=num_cpus, max_retries=max_retries,
                                workers=workers, parquet=output)
    except StudyError as exc:
        fail(str(exc))
    except KeyboardInterrupt:
        typer.echo("interrupted: the runs stored so far stay; run the same command again to resume", err=True)
        raise typer.Exit(130)
    except ConnectionError as exc:  # ray.init could not reach --address / RAY_ADDRESS
        fail(f"cannot connect to the Ray cluster: {exc}")
    if as_json:
        print_json(summary)
    else:
        typer.echo(f"study {summary['name']!r}: {summary['stored']}/{summary['points']} runs stored "
                   f"({summary['ran']} run now, {summary['skipped']} skipped as already stored, "
                   f"{summary['failed']} failed); {summary['status']}; {summary['parquet']} "
                   f"({summary['parquet_rows']} rows), {summary['wall_s']:.1f} s")
    if summary["status"] != "completed":
        raise typer.Exit(1)
