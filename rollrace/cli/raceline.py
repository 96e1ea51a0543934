"""`rollrace raceline TRACK -o FILE`: the minimum-lap-time raceline of a track, as JSON (and CSV)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from rollrace.cli.common import fail, print_json


def _solve_with_progress(track, params, quiet: bool = False):
    """optimize_raceline with its progress on stderr (stdout stays clean): a bar in a terminal,
    else a line every few seconds; nothing when quiet (--json)."""
    from controller.raceline.solve import optimize_raceline
    from rollrace.cli.progress import Progress

    with Progress("raceline", 100, "%", quiet=quiet) as bar:
        return optimize_raceline(track, params, progress=lambda f, msg: bar.set(round(100 * f), msg))


def raceline_cmd(
    track: Annotated[str, typer.Argument(help="Track file: JSON (segments or points) or TUMFTM .csv.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Raceline JSON to write.")],
    csv: Annotated[Optional[Path], typer.Option("--csv", help="Also write a TUMFTM-style CSV.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON summary only.")] = False,
    params_file: Annotated[Optional[Path], typer.Option("--params", help="Parameter overrides (TOML/JSON).")] = None,
) -> None:
    """Optimize the minimum-lap-time raceline of TRACK (the paper's dynamics and bounds)."""
    from rollrace.cli.setup import load_params_checked, load_track_checked
    from controller.raceline.files import save_raceline_csv, save_raceline_json
    from controller.raceline.solve import RacelineError

    params = load_params_checked(params_file, None)
    trk = load_track_checked(Path(track), params)
    for path in (output, csv):
        if path is not None and (path.is_dir() or not path.parent.is_dir()):
            fail(f"cannot write {path}: " + ("it is a directory" if path.is_dir() else "no such directory"))
    try:
        rl = _solve_with_progress(trk, params, quiet=as_json)
    except RacelineError as exc:
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1)
    for path, save in ((output, save_raceline_json), (csv, save_raceline_csv)):
        if path is None:
            continue
        try:
            save(rl, path)
        except OSError as exc:
            fail(f"cannot write {path}: {exc.strerror or exc}")
    summary = {"lap_time_s": rl.lap_time_s, "solve_time_s": rl.solve_time_s, "status": rl.status,
               "max_speed_mps": float(rl.v.max()), "n_points": len(rl.s)}
    if as_json:
        print_json(summary)
        return
    typer.echo(f"raceline of {rl.track}: lap time {rl.lap_time_s:.3f} s, solve time {rl.solve_time_s:.2f} s "
               f"({rl.iterations} IPOPT iterations, {rl.status}), max speed {rl.v.max():.2f} m/s, "
               f"min speed {rl.v.min():.2f} m/s, length {rl.length_m:.3f} m, {len(rl.s)} points")
    typer.echo(f"wrote {output}" + (f" and {csv}" if csv is not None else ""))


def register(app: typer.Typer) -> None:
    app.command("raceline")(raceline_cmd)
