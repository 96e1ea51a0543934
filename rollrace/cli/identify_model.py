"""`rollrace identify --maneuver` and `--model`: excite a plant, then fit the MPC's vehicle model
to what it did (controller.sysid)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional, Sequence

import typer

from controller.jsonsafe import clean
from rollrace.cli.common import fail, print_json


def run_maneuver_cmd(plant_name: str, kind: str, duration_s: float, seed: int, roll: bool,
                     params_file: Optional[Path], robot_model: Optional[Path], out: Optional[Path]) -> Path:
    """Drive one maneuver, write its run file; the path written."""
    import math

    from controller.params import ParamsError, load_params
    from controller.registry import make_plant
    from controller.runfile import write_run
    from controller.sysid.maneuver import Maneuver, run_maneuver
    from controller.sysid.report import maneuver_document

    try:
        params = load_params(params_file)
        maneuver = Maneuver(kind=kind, duration_s=duration_s, seed=seed)
        plant = make_plant(plant_name, params, seed=seed, robot_model=str(robot_model) if robot_model else None)
    except (ParamsError, ValueError) as exc:
        fail(str(exc))
    out = out or Path(f"maneuver_{plant_name}_{kind}_{seed}.json")
    from rollrace.cli.progress import Progress

    with Progress(f"maneuver {kind} on {plant_name}", round(duration_s), "s simulated") as bar:
        result = run_maneuver(plant, params, maneuver, roll=roll, on_progress=lambda t, total: bar.set(round(t)))
    try:
        write_run(maneuver_document(result, plant=plant_name, params=params, maneuver=maneuver, roll=roll), out)
    except OSError as exc:
        fail(f"cannot write {out}: {exc.strerror or exc}")
    s = result["samples"]
    typer.echo(f"{out}: {result['status']}, {len(s['t'])} samples over {s['t'][-1]:.1f} s "
               f"(|psi_dot| <= {abs(s['psi_dot']).max():.2f} rad/s, |theta| <= {math.degrees(abs(s['theta']).max()):.2f} [deg])")
    return out


def _series(path: Path, skip_s: float):
    from controller.sysid.fit import FitError, Series

    try:
        doc = json.loads(path.read_text())
        return Series.of(doc["samples"], t0=skip_s), doc.get("meta", {})
    except (OSError, ValueError, KeyError, TypeError) as exc:
        if isinstance(exc, FitError):
            fail(f"{path}: {exc}")
        fail(f"{path}: not a run file ({exc})")


def fit_model_cmd(runs: Sequence[Path], checks: Sequence[Path], names: str, horizon_s: float, skip_s: float,
                  params_file: Optional[Path], robot_model: Optional[Path], out: Optional[Path],
                  as_json: bool, channels: str = "psi_dot,theta", prior_from: str = "params",
                  bound_factor: float = 10.0) -> None:
    """Fit the vehicle model to `runs`, print the table and the prediction errors on runs + checks."""
    from controller.params import ParamsError, load_params, with_overrides
    from controller.sysid.fit import FitError, fit_vehicle, prediction_errors
    from controller.sysid.report import format_errors, format_fit, params_overrides

    if not runs:
        fail("--model needs at least one run file to fit (a maneuver: rollrace identify --maneuver steps)")
    if not (0.0 < horizon_s <= 3.0) or skip_s < 0 or not bound_factor > 1.0:
        fail("--horizon-s must be in (0, 3], --skip-s >= 0 and --bound-factor above 1")
    if prior_from not in ("params", "mjcf"):
        fail(f"--prior must be params or mjcf, not {prior_from!r}")
    fitted = [_series(p, skip_s) for p in runs]
    checked = [_series(p, skip_s) for p in checks]
    mjcf = _mjcf_values(robot_model, [m for _, m in fitted], force=prior_from == "mjcf")
    try:
        params = load_params(params_file)
        if prior_from == "mjcf":
            from controller.robot.mass_props import model_prior

            params = with_overrides(params, {"vehicle": model_prior(mjcf)})
        prior = params.vehicle
    except ParamsError as exc:
        fail(str(exc))
    chosen = tuple(n.strip() for n in names.split(",") if n.strip())
    chans = tuple(c.strip() for c in channels.split(",") if c.strip())
    import time

    t0 = time.monotonic()
    if not as_json:  # the fit has no progress of its own: say what runs, and when it ends
        typer.echo(f"fitting {', '.join(chosen)} to {len(runs)} run(s) on {', '.join(chans)} ...", err=True)
    try:
        fit = fit_vehicle([s for s, _ in fitted], prior, chosen, horizon_s=horizon_s, channels=chans,
                          bound_factor=bound_factor)
    except FitError as exc:
        fail(str(exc))
    if not as_json:
        typer.echo(f"fitted in {time.monotonic() - t0:.1f} s", err=True)
    errors = {}
    for path, (series, _) in zip([*runs, *checks], [*fitted, *checked]):
        errors[path.name] = {"prior": prediction_errors(series, prior), "identified": prediction_errors(series, fit.vehicle)}
    if out is not None:
        _write_toml(out, params_overrides(fit), runs)
    if as_json:
        print_json(clean({"prior": {n: getattr(prior, n) for n in chosen}, "identified": {n: getattr(fit.vehicle, n) for n in chosen},
                          "data_share": fit.data_share, "held_by_prior": list(fit.held_by_prior),
                          "at_bound": list(fit.at_bound),
                          "combinations": fit.combinations, "mjcf": mjcf, "cost": fit.cost, "cost_prior": fit.cost_prior,
                          "prediction_errors": {r: {m: {str(h): row for h, row in by_h.items()} for m, by_h in ms.items()}
                                                for r, ms in errors.items()}}))
        return
    typer.echo(format_fit(fit, mjcf))
    typer.echo("\nPrediction RMSE, the model alone from the measured state (0.1 s: one MPC step):\n")
    typer.echo(format_errors(errors))
    if out is not None:
        typer.echo(f"\nwrote {out} (use it as --params)")


def _mjcf_values(robot_model: Optional[Path], metas, force: bool = False) -> dict | None:
    """The Go2-W MJCF's own numbers, where the runs come from the MuJoCo plant (or a model is named)."""
    if not force and robot_model is None and not any(m.get("plant") == "mujoco" for m in metas):
        return None
    from controller.robot.go2w_model import ModelError, load_model
    from controller.robot.mass_props import vehicle_of_model

    try:
        return vehicle_of_model(load_model(str(robot_model) if robot_model else None))
    except ModelError as exc:
        fail(str(exc))


def _write_toml(path: Path, overrides: dict, runs: Sequence[Path]) -> None:
    import tomli_w

    head = ("# The MPC's vehicle model identified by `rollrace identify --model` from\n"
            + "".join(f"#   {p}\n" for p in runs) + "# Use with --params (the roll OFF runs': --params-off).\n")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(head + tomli_w.dumps(overrides))
    except OSError as exc:
        fail(f"cannot write {path}: {exc.strerror or exc}")
