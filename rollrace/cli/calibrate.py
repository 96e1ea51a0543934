"""`rollrace calibrate`: fit a simulator's plant parameters to the paper's roll OFF row, then drive roll ON."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rollrace.cli.common import fail
from rollrace.cli.progress import Progress
from rollrace.cli.setup import load_params_checked, load_track_checked


def register(app: typer.Typer) -> None:
    @app.command("calibrate")
    def calibrate_cmd(
        target: str = typer.Option("paper-off", "--target", help="What to match: paper-off (the paper's roll OFF row; the only one)."),
        plant: str = typer.Option("fourwheel", "--plant", "-p", help="fourwheel or mujoco."),
        out: Path = typer.Option(Path("data/calibration"), "--output", "-o", help="Folder: calibrated_PLANT.toml, report.md, calibration.json."),
        evaluations: int = typer.Option(40, "--evaluations", help="Roll OFF runs the fit may drive (Nelder-Mead)."),
        fit_laps: int = typer.Option(3, "--fit-laps", help="Timed laps per fit run (after an out-lap)."),
        laps: int = typer.Option(10, "--laps", "-n", help="Laps of the final roll OFF and roll ON runs."),
        track: Path = typer.Option(Path("tracks/l_track.json"), "--track", help="Track file (the paper's: the L-track)."),
        params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides to start from."),
        params_on_file: Optional[Path] = typer.Option(None, "--params-on", help="The roll ON run's overrides instead of --params (its own identified MPC model: rollrace identify --model); never fitted on."),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress lines."),
    ) -> None:
        """Fit a simulator's plant parameters to the paper's roll OFF row, then drive roll OFF and ON.

        Which parameters, and why: controller/calibrate.py. The fit drives roll OFF
        alone; the final roll OFF and roll ON runs use the fitted values, and every
        row is reported against the paper's. Writes the preset (a --params file),
        report.md and calibration.json. fourwheel: about 3 s a fit run."""
        from controller.calibrate import CALIBRATED, calibrate, format_report

        if target != "paper-off":
            fail(f"--target must be paper-off (the paper's roll OFF row), got {target!r}")
        if plant not in CALIBRATED:
            fail(f"--plant must be one of {', '.join(CALIBRATED)}, got {plant!r}")
        if evaluations < 1 or fit_laps < 1 or not 1 <= laps <= 100:
            fail("--evaluations and --fit-laps must be at least 1, --laps 1-100")
        params = load_params_checked(params_file, None, plant)
        params_on = None if params_on_file is None else load_params_checked(params_on_file, None, plant)
        trk = load_track_checked(track, params)
        # steps: the fit's runs (at most --evaluations; Nelder-Mead may stop sooner), then the two final runs
        with Progress("calibrate", evaluations + 2, "runs", quiet=quiet) as bar:
            def say(msg: str) -> None:
                bar.step(msg) if msg.startswith("[") else bar.note(msg)  # "[k/N] objective ...": one fit run

            result = calibrate(trk, plant, params, out, evaluations=evaluations, fit_laps=fit_laps, report_laps=laps,
                               progress=say, params_on=params_on, start=_table(params_file),
                               start_on=_table(params_on_file),
                               lap_progress=lambda name, n: bar.on_lap(name, n, per_run=True))
        typer.echo(format_report(result))
        typer.echo(f"\npreset: {result['preset']} (use it with --params); report.md and calibration.json in {out}")


def _table(path: Optional[Path]) -> dict:
    """A --params file's override table as written (already checked by load_params_checked)."""
    if path is None:
        return {}
    from controller.params import read_overrides

    return read_overrides(path)
