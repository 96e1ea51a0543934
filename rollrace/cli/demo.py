"""`rollrace demo`: the main job from the CLI (what `make run` does until the server exists).

L-track raceline, 10 laps roll ON and 10 roll OFF on the bicycle plant, their comparison.
"""

from __future__ import annotations

from pathlib import Path

import typer

from rollrace.cli.setup import load_inputs, summary_table


def register(app: typer.Typer) -> None:
    @app.command("demo")
    def demo(
        track: Path = typer.Option(Path("tracks/l_track.json"), "--track", help="Track file."),
        laps: int = typer.Option(10, "--laps", min=1, max=100, help="Laps per run."),
        plant: str = typer.Option("bicycle", "--plant", help="Plant to drive."),
        out_dir: Path = typer.Option(Path("data/runs"), "--out", help="Where the two run files go."),
        as_json: bool = typer.Option(False, "--json", help="Print the comparison as JSON only (no progress)."),
    ) -> None:
        """Raceline, roll ON and roll OFF runs, and their comparison, in one go.

        Progress (a line per lap, with the ETA) goes to stderr."""
        from rollrace.cli.common import fail, print_json
        from rollrace.cli.progress import Progress
        from controller.jsonsafe import clean
        from controller.laps import compare, format_compare
        from controller.loop import run_laps
        from controller.registry import make_plant
        from controller.runfile import run_document, write_run

        say = (lambda msg: None) if as_json else typer.echo
        params, trk, rl = load_inputs(track, None, None, None, quiet=as_json)
        say(f"raceline: {rl.lap_time_s:.3f} s lap, max speed {rl.v.max():.2f} m/s")
        docs = {}
        with Progress("demo", 2 * laps, "laps", quiet=as_json) as progress:
            for roll in (True, False):
                name = f"roll {'ON' if roll else 'OFF'}"
                try:
                    plant_obj = make_plant(plant, params, seed=0)
                except ValueError as exc:
                    fail(str(exc))
                progress.note(f"driving {laps} laps with {name} on the {plant} plant")
                res = run_laps(trk, rl, plant_obj, params, roll=roll, laps=laps, on_lap=progress.on_lap(name, laps))
                doc = run_document(res, track=trk, raceline=rl, plant=plant, roll=roll, seed=0, params=params,
                                   clock="lockstep", roll_model=getattr(plant_obj, "roll_model", None))
                path = out_dir / f"demo_{plant}_roll_{'on' if roll else 'off'}.json"
                try:
                    write_run(doc, path)
                except OSError as exc:
                    fail(f"cannot write {path}: {exc.strerror or exc}")
                say(summary_table(doc))
                say(f"written {path}")
                docs[roll] = doc
        cmp = compare(docs[True], docs[False])
        if as_json:
            print_json(clean(cmp))
        else:
            typer.echo(format_compare(cmp))
