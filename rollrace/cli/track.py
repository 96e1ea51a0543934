"""`rollrace track validate|show`: check a track file and summarize its geometry."""

from __future__ import annotations

from typing import Annotated

import numpy as np
import typer

from rollrace.cli.common import fail, print_json

TrackArg = Annotated[str, typer.Argument(help="Track file: JSON (segments or points) or TUMFTM .csv.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Machine-readable output.")]


def _load(path: str):
    from controller.track.geometry import TrackError, load_track

    try:
        return load_track(path)
    except TrackError as exc:
        fail(str(exc))


def _min_radius(kappa: np.ndarray) -> float | None:
    k = float(np.max(np.abs(kappa)))
    return None if k == 0 else 1.0 / k


def validate(track: TrackArg, robot_width_m: Annotated[float | None, typer.Option(
        "--robot-width", help="Robot width in m; default from the vehicle parameters.")] = None,
        json: JsonOpt = False) -> None:
    """Check that TRACK is closed, does not cross itself and is wide enough for the robot."""
    from controller.track.geometry import TrackError
    from controller.track.check import validate_track

    t = _load(track)
    try:
        validate_track(t, robot_width_m)
    except TrackError as exc:
        fail(str(exc))
    r = _min_radius(t.kappa)
    if json:
        print_json({"ok": True, "name": t.name, "length_m": t.length_m, "width_m": t.width_m,
                    "min_radius_m": r})
        return
    radius = "none (straight)" if r is None else f"{r:.3f} m"
    typer.echo(f"OK {t.name}: length {t.length_m:.3f} m, width {t.width_m:.3f} m, min radius {radius}")


def show(track: TrackArg, json: JsonOpt = False) -> None:
    """Summarize TRACK: length, segments or points, curvature range, width."""
    t = _load(track)
    kind = "segments" if "segments" in t.source else "points"
    info = {
        "name": t.name,
        "source": kind,
        f"n_{kind}": len(t.source[kind]),
        "length_m": t.length_m,
        "samples": len(t.s),
        "ds_m": t.ds,
        "kappa_min": float(t.kappa.min()),
        "kappa_max": float(t.kappa.max()),
        "min_radius_m": _min_radius(t.kappa),
        "width_m": t.width_m,
        "turns": t.turns,
    }
    if json:
        print_json(info)
        return
    typer.echo(f"{t.name}: {info[f'n_{kind}']} {kind}, length {t.length_m:.3f} m, width {t.width_m:.3f} m")
    typer.echo(f"  curvature {info['kappa_min']:+.3f} .. {info['kappa_max']:+.3f} 1/m, "
               f"{len(t.s)} samples at ds {t.ds:.4f} m, {t.turns:+d} turn(s) per lap")


def register(app: typer.Typer) -> None:
    sub = typer.Typer(help="Track files: validate and show.", no_args_is_help=True)
    sub.command("validate")(validate)
    sub.command("show")(show)
    app.add_typer(sub, name="track")
