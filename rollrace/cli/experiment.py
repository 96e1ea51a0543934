"""`rollrace experiment`: the paper's roll ON vs OFF table on a plant, and a speed-limit sweep."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rollrace.cli.common import fail, print_json
from rollrace.cli.progress import Progress
from rollrace.cli.setup import (LOWLEVEL_HELP, OUT_LAP_HELP, START_HELP, POLICY_HELP, load_params_checked, load_track_checked, run_counts,
                                v_max_option)

experiment_app = typer.Typer(help="Experiments: roll ON vs OFF (the paper's table), speed-limit sweep.",
                             no_args_is_help=True)


def register(app: typer.Typer) -> None:
    app.add_typer(experiment_app, name="experiment")


def _spec(plant: str, robot_model: Optional[Path], seed: int):
    from controller.experiment import PlantSpec
    from controller.params import ParamsError
    from controller.registry import REALTIME_ONLY, check_plant_options

    try:
        check_plant_options(plant, robot_model=str(robot_model) if robot_model else None)
    except ParamsError as exc:
        fail(str(exc))
    if plant in REALTIME_ONLY:
        fail(f"experiments run on simulated time; the {plant} plant is the robot: drive it with "
             f"`rollrace run --plant {plant} --clock realtime`")
    return PlantSpec(plant, str(robot_model) if robot_model else None, seed)


@experiment_app.command("paper-table")
def paper_table_cmd(
    plant: str = typer.Option("fourwheel", "--plant", "-p", help="bicycle, fourwheel or mujoco."),
    laps: int = typer.Option(10, "--laps", "-n", help="Laps per run (1-100)."),
    out: Path = typer.Option(Path("data/experiments/paper-table"), "--output", "-o", help="Output directory."),
    track: Path = typer.Option(Path("tracks/l_track.json"), "--track", help="Track file."),
    v_max: Optional[float] = typer.Option(None, "--v-max", help="v_max in m/s (default 3.0, the paper's)."),
    v_max_old: Optional[float] = typer.Option(None, "--vmax", hidden=True),
    params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides."),
    params_off_file: Optional[Path] = typer.Option(None, "--params-off", help="The roll OFF runs' overrides instead of --params (a model identified on roll OFF maneuvers)."),
    robot_model: Optional[Path] = typer.Option(None, "--robot-model", help="Go2-W MJCF for the mujoco plant."),
    lowlevel: Optional[str] = typer.Option(None, "--lowlevel", help=LOWLEVEL_HELP),
    policy: Optional[str] = typer.Option(None, "--policy", help=POLICY_HELP),
    start: Optional[str] = typer.Option(None, "--start", help=START_HELP),
    out_lap: Optional[bool] = typer.Option(None, "--out-lap/--no-out-lap", help=OUT_LAP_HELP),
    baseline: str = typer.Option("paper", "--baseline", help="Roll OFF baseline: paper (M_theta = 0, the paper's costs), "
                                                              "fair (no theta* term, a soft |LTR| bound instead; "
                                                              "controller/mpc/roll_off.py) or both (two tables)."),
    seed: int = typer.Option(0, "--seed", help="Seed."),
    as_json: bool = typer.Option(False, "--json", help="Print the comparison as JSON."),
) -> None:
    """Roll OFF and roll ON runs, the comparison in the paper's layout and the LTR vs a_y figure."""
    from controller.experiment import paper_table
    from controller.mpc.roll_off import BASELINES

    if baseline not in (*BASELINES, "both"):
        fail(f"--baseline must be paper, fair or both, got {baseline!r}")
    laps, seed = run_counts(laps, seed)
    spec = _spec(plant, robot_model, seed)
    params = load_params_checked(params_file, v_max_option(v_max, v_max_old), plant, lowlevel, policy, start, out_lap)
    params_off = None if params_off_file is None else load_params_checked(
        params_off_file, v_max_option(v_max, v_max_old), plant, lowlevel, policy, start, out_lap)
    trk = load_track_checked(track, params)
    n_runs = (len(BASELINES) if baseline == "both" else 1) + 1
    with Progress("paper-table", n_runs * laps, "laps", quiet=as_json) as bar:
        result = paper_table(trk, spec, params, laps, out, progress=bar.note, baseline=baseline, params_off=params_off,
                             lap_progress=bar.on_lap)
    if as_json:
        print_json(result["compare"] if baseline != "both" else result["compares"])
    else:
        typer.echo(result["table"])
        typer.echo(f"runs, table.txt, compare.json and figures ({', '.join(result['figures'])}) in {out}")


@experiment_app.command("sweep")
def sweep_cmd(
    plant: str = typer.Option("fourwheel", "--plant", "-p", help="bicycle, fourwheel or mujoco."),
    vmax_from: float = typer.Option(2.0, "--from", help="First v_max in m/s."),
    vmax_to: float = typer.Option(4.0, "--to", help="Last v_max in m/s."),
    step: float = typer.Option(0.25, "--step", help="v_max step in m/s."),
    laps: int = typer.Option(10, "--laps", "-n", help="Laps per run (1-100)."),
    out: Path = typer.Option(Path("data/experiments/sweep"), "--output", "-o", help="Output directory."),
    track: Path = typer.Option(Path("tracks/l_track.json"), "--track", help="Track file."),
    params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides."),
    robot_model: Optional[Path] = typer.Option(None, "--robot-model", help="Go2-W MJCF for the mujoco plant."),
    lowlevel: Optional[str] = typer.Option(None, "--lowlevel", help=LOWLEVEL_HELP),
    policy: Optional[str] = typer.Option(None, "--policy", help=POLICY_HELP),
    seed: int = typer.Option(0, "--seed", help="Seed."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Raise v_max step by step; report, for roll ON and OFF, the highest v_max that stays clean."""
    from controller.experiment import format_sweep, speed_sweep

    if not (0 < vmax_from <= vmax_to) or step <= 0:
        fail("need 0 < --from <= --to and --step > 0")
    laps, seed = run_counts(laps, seed)
    spec = _spec(plant, robot_model, seed)
    params = load_params_checked(params_file, None, plant, lowlevel, policy)
    trk = load_track_checked(track, params)
    n = int(round((vmax_to - vmax_from) / step)) + 1
    vmaxes = [round(vmax_from + i * step, 6) for i in range(n) if vmax_from + i * step <= vmax_to + 1e-9]
    for v in (vmaxes[0], vmaxes[-1]):  # the sweep's ends: the same rules as one run's --v-max
        load_params_checked(params_file, v, None, lowlevel, policy)
    with Progress("sweep", 2 * len(vmaxes) * laps, "laps", quiet=as_json) as bar:
        result = speed_sweep(trk, spec, params, vmaxes, laps, out, progress=bar.note, lap_progress=bar.on_lap)
    print_json(result) if as_json else typer.echo(format_sweep(result))


@experiment_app.command("table")
def table_cmd(
    outputs: list[str] = typer.Argument(..., help="paper-table output folders, each NAME=DIR or DIR (named by the folder)."),
    no_paper: bool = typer.Option(False, "--no-paper", help="Leave out the paper's hardware rows."),
    as_json: bool = typer.Option(False, "--json", help="Print JSON."),
) -> None:
    """Several paper-table outputs in one table beside the paper's hardware row.

    One block per output (plants, MPC models, calibrated presets): roll OFF
    (paper baseline, fair baseline where driven) and roll ON, the mean lap, peak
    a_y over the timed laps, both LTRs (formula, contact) and roll ON's best
    matched-a_y cut against each baseline. Recomputed from the run files."""
    from controller.experiment_table import fidelity_table, format_table
    from controller.laps import LapsError

    pairs = []
    for item in outputs:
        name, _, d = item.rpartition("=") if "=" in item else (Path(item).name, "", item)
        if not Path(d).is_dir():
            fail(f"{d}: not a folder (give paper-table's -o folders)")
        pairs.append((name, Path(d)))
    try:
        rows = fidelity_table(pairs, with_paper=not no_paper)
    except LapsError as exc:
        fail(str(exc))
    print_json(rows) if as_json else typer.echo(format_table(rows))
