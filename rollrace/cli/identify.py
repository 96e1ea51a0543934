"""`rollrace identify`: the paper's delivery identification on recorded runs, with confidence intervals."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from controller.jsonsafe import clean
from rollrace.cli.common import fail, print_json

INPUT_LABELS = (("a_x", "a_x"), ("m_psi", "M_psi"), ("m_theta", "M_theta"))


def run_samples(path: Path) -> dict:
    """A run file's samples, checked for what the identification reads; one-line failure otherwise."""
    from controller.rl.evaluate import COMMAND_COLUMNS, STATE_COLUMNS

    try:
        doc = json.loads(path.read_text())
        samples = doc["samples"]
        missing = [c for c in ("t", *STATE_COLUMNS, *COMMAND_COLUMNS) if c not in samples]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        fail(f"{path}: not a run file ({exc})")
    if missing:
        fail(f"{path}: the samples lack {', '.join(missing)}")
    if len(samples["t"]) < 50:
        fail(f"{path}: {len(samples['t'])} samples: too short to identify anything")
    return samples


def register(app: typer.Typer) -> None:
    @app.command("identify")
    def identify_cmd(
        runs: list[Path] = typer.Argument(..., help="Run files (rollrace run -o, experiment paper-table -o)."),
        params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides (the MPC's model)."),
        resamples: int = typer.Option(200, "--resamples", help="Bootstrap resamples for the intervals (0: none)."),
        block_s: float = typer.Option(1.0, "--block-s", help="Bootstrap block length [s]."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    ) -> None:
        """Per run and input (a_x, M_psi, M_theta): the delay of delivered vs commanded by
        cross-correlation and the delivery gain through the origin on the delay-aligned signals
        (the paper's sec. MPC Gain Tuning), with 95 % moving-block bootstrap intervals. The
        delivered command is the measured motion through the MPC's own model; the commanded one
        is the telemetry's, as it reached the low level (so an MPC-to-robot latency before it
        does not show in the delay)."""
        from controller.params import ParamsError, load_params
        from controller.rl.evaluate import delivery_of_samples

        if resamples < 0 or not block_s > 0:
            fail("--resamples must be >= 0 and --block-s positive")
        try:
            params = load_params(params_file)
        except ParamsError as exc:
            fail(str(exc))
        rows = {str(p): delivery_of_samples(run_samples(p), params, resamples=resamples, block_s=block_s)
                for p in runs}
        if as_json:
            print_json(clean(rows))
            return
        paper = params.delivery
        typer.echo("| run | input | gain | gain 95 % | delay [s] | delay 95 % [s] | RMSE | samples | paper gain |")
        typer.echo("|---|---|---|---|---|---|---|---|---|")
        for name, r in rows.items():
            for key, label in INPUT_LABELS:
                x = r[key]
                if x["gain"] != x["gain"]:
                    typer.echo(f"| {name} | {label} | - | - | - | - | - | {x['n']} | {getattr(paper, key):.2f} |")
                    continue
                ci = x.get("gain_ci", [float("nan")] * 2)
                dci = x.get("delay_ci_s", [float("nan")] * 2)
                typer.echo(f"| {name} | {label} | {x['gain']:.3f} | {ci[0]:.3f} - {ci[1]:.3f} | {x['delay_s']:.2f} | "
                           f"{dci[0]:.2f} - {dci[1]:.2f} | {x['rmse']:.3f} | {x['n']} | {getattr(paper, key):.2f} |")
