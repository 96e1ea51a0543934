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
    ) -> None:
        """Raceline, roll ON and roll OFF runs, and their comparison, in one go."""
        from rollrace.cli.common import fail
        from controller.laps import compare, format_compare
        from controller.loop import run_laps
        from controller.registry import make_plant
        from controller.runfile import run_document, write_run

        params, trk, rl = load_inputs(track, None, None, None, quiet=False)
        typer.echo(f"raceline: {rl.lap_time_s:.3f} s lap, max speed {rl.v.max():.2f} m/s")
        docs = {}
        for roll in (True, False):
            try:
                plant_obj = make_plant(plant, params, seed=0)
            except ValueError as exc:
                fail(str(exc))
            typer.echo(f"driving {laps} laps with roll {'ON' if roll else 'OFF'} ...")
            res = run_laps(trk, rl, plant_obj, params, roll=roll, laps=laps)
            doc = run_document(res, track=trk, raceline=rl, plant=plant, roll=roll, seed=0, params=params,
                               clock="lockstep", roll_model=getattr(plant_obj, "roll_model", None))
            path = out_dir / f"demo_{plant}_roll_{'on' if roll else 'off'}.json"
            write_run(doc, path)
            typer.echo(summary_table(doc))
            typer.echo(f"written {path}")
            docs[roll] = doc
        typer.echo(format_compare(compare(docs[True], docs[False])))
