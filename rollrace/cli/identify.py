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
    return run_file(path)[0]


def run_file(path: Path) -> tuple[dict, dict]:
    """(samples, meta) of a run file, the samples checked as run_samples says."""
    from controller.sysid.delivery import COMMAND_COLUMNS, STATE_COLUMNS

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
    meta = doc.get("meta")
    return samples, meta if isinstance(meta, dict) else {}


def register(app: typer.Typer) -> None:
    @app.command("identify")
    def identify_cmd(
        runs: Optional[list[Path]] = typer.Argument(None, help="Run files (rollrace run -o, experiment paper-table -o, --maneuver -o)."),
        params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides (the MPC's model; with --model the fit's prior)."),
        resamples: int = typer.Option(200, "--resamples", help="Bootstrap resamples for the intervals (0: none)."),
        block_s: float = typer.Option(1.0, "--block-s", help="Bootstrap block length in s."),
        command: str = typer.Option("received", "--command", help="The commanded signal: received (the low level's, after the latency) or issued (the MPC's first input of its newest plan, before the latency)."),
        maneuver: Optional[str] = typer.Option(None, "--maneuver", help="Drive an excitation maneuver instead (steps or chirp) and write its run file."),
        plant: str = typer.Option("mujoco", "--plant", help="--maneuver: the plant (bicycle, fourwheel, mujoco)."),
        duration_s: float = typer.Option(40.0, "--duration-s", help="--maneuver: its length in s."),
        seed: int = typer.Option(0, "--seed", help="--maneuver: the random steps' seed."),
        roll: bool = typer.Option(True, "--roll/--no-roll", help="--maneuver: roll ON (M_theta excited, the legs lean) or OFF."),
        robot_model: Optional[Path] = typer.Option(None, "--robot-model", help="A Go2-W MJCF (the maneuver's plant, the --model table's MJCF column)."),
        out: Optional[Path] = typer.Option(None, "-o", "--out", help="--maneuver: the run file; --model: the identified params TOML."),
        model: bool = typer.Option(False, "--model", help="Fit the MPC's vehicle model (m, I_z, I_x, h, w, L_f, L_r, C_af, C_ar) to the runs."),
        fit_names: str = typer.Option("m,i_z,i_x,h,w,l_f,l_r,c_af,c_ar", "--fit", help="--model: the parameters to fit, comma-separated."),
        checks: Optional[list[Path]] = typer.Option(None, "--check", help="--model: more runs to report prediction errors on (not fitted)."),
        channels: str = typer.Option("psi_dot,theta", "--channels", help="--model: the predicted channels fitted (psi_dot, beta, theta, a_y)."),
        prior_from: str = typer.Option("params", "--prior", help="--model: start from the --params vehicle table (params) or the MJCF's own mass, inertia and geometry (mjcf)."),
        bound_factor: float = typer.Option(10.0, "--bound-factor", help="--model: each parameter stays within this factor of its prior."),
        horizon_s: float = typer.Option(0.5, "--horizon-s", help="--model: the fit's prediction horizon in s."),
        skip_s: float = typer.Option(1.0, "--skip-s", help="--model: leave out each run's first seconds (the start)."),
        as_json: bool = typer.Option(False, "--json", help="Print JSON."),
    ) -> None:
        """Delivery identification on run files: each input's delay and gain, with 95 % intervals.

        Per run and input: the delay of delivered vs commanded by cross-correlation
        and the delivery gain through the origin on the delay-aligned signals (the
        paper's sec. MPC Gain Tuning), with 95 % moving-block bootstrap intervals.
        The delivered command is the measured motion through the MPC's own model;
        the commanded one is the telemetry's, as it reached the low level (so an
        MPC-to-robot latency before it does not show in the delay), or with
        --command issued the MPC's first input of its newest plan (run files of this
        version).

        Our loop executes each plan at the time it was planned for, so a latency is
        mostly absorbed by the plan's own forecast, not a pure delay: at 0.05 s and
        0.1 s of latency the bicycle's issued-command delay is 0.02 s
        (docs/identification.md).

        --maneuver steps|chirp drives a plant through an excitation maneuver
        (yaw-rate and M_theta steps or sweeps at held speeds) and writes its run
        file. --model fits the MPC's vehicle model to run files (maneuvers or laps)
        and prints prior, identified and MJCF values with each model's 0.1 s and 1 s
        prediction errors; -o writes the identified params TOML."""
        from rollrace.cli import identify_model

        runs, checks = list(runs or []), list(checks or [])
        if maneuver is not None:
            if runs or model:
                fail("--maneuver drives a new run: give it no run files and no --model")
            identify_model.run_maneuver_cmd(plant, maneuver, duration_s, seed, roll, params_file, robot_model, out)
            return
        if model:
            identify_model.fit_model_cmd(runs, checks, fit_names, horizon_s, skip_s, params_file, robot_model, out,
                                         as_json, channels=channels, prior_from=prior_from,
                                         bound_factor=bound_factor)
            return
        if not runs:
            fail("give run files to identify (or --maneuver KIND to drive one)")
        from controller.params import ParamsError, load_params
        from controller.sysid.delivery import COMMAND_COLUMNS, delivery_of_samples
        from controller.telemetry import ISSUED_COLUMNS

        if resamples < 0 or not block_s > 0:
            fail("--resamples must be >= 0 and --block-s positive")
        if command not in ("issued", "received"):
            fail(f"--command must be issued or received, not {command!r}")
        try:
            params = load_params(params_file)
        except ParamsError as exc:
            fail(str(exc))
        rows = {}
        for p in runs:
            samples, meta = run_file(p)
            has_issued = all(c in samples for c in ISSUED_COLUMNS)
            if command == "issued" and not has_issued:
                fail(f"{p}: no issued-command columns (recorded by runs of this version; use --command received)")
            which = command
            rows[str(p)] = delivery_of_samples(samples, params, resamples=resamples, block_s=block_s,
                                               commands=ISSUED_COLUMNS if which == "issued" else COMMAND_COLUMNS,
                                               plant=meta.get("plant"), roll_model=meta.get("roll_model"))
            rows[str(p)]["command"] = which
        if as_json:
            print_json(clean(rows))
            return
        paper = params.delivery
        typer.echo("Commanded: " + ", ".join(f"{n}: {r['command']}" for n, r in rows.items())
                   + " (issued = the MPC's command before the latency; received = the low level's)\n")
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
        why = [(name, label, r[key]["why_not"]) for name, r in rows.items() for key, label in INPUT_LABELS
               if r[key].get("why_not")]
        for name, label, text in why:  # controller.sysid.delivery.why_not_identifiable
            typer.echo(f"\n{name}: {label} is not identifiable from this run: {text}")
