"""Loading what a command needs (parameters, track, raceline) with one-line errors."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Optional

import typer

from rollrace.cli.common import fail


def v_max_option(v_max: Optional[float], old: Optional[float]) -> Optional[float]:
    """--v-max, or the hidden --vmax it was spelled before (deprecated); not both."""
    if v_max is not None and old is not None:
        fail("give --v-max only (--vmax is its old spelling)")
    return v_max if v_max is not None else old


def run_counts(laps: int, seed: int) -> tuple[int, int]:
    """(laps, seed) inside the run-input limits every entry uses (controller.run_inputs)."""
    from controller.params import ParamsError
    from controller.run_inputs import check_int

    try:
        return check_int(laps, "laps"), check_int(seed, "seed")
    except ParamsError as exc:
        fail(str(exc))


LOWLEVEL_HELP = "Low level on the mujoco and go2w plants: model (model-based, the default) or policy (RL)."
POLICY_HELP = "Policy of the policy low level: a shipped policy's name or a .onnx/.pt file (alone: implies --lowlevel policy)."
START_HELP = "Start: flying (at the raceline's speed, the default) or standing (at rest); params laps.start."
OUT_LAP_HELP = "Drive an untimed out-lap first; metrics over the timed laps only (params laps.out_lap)."


def load_params_checked(params_file: Optional[Path], v_max: Optional[float], plant: Optional[str] = None,
                        lowlevel: Optional[str] = None, policy: Optional[str] = None,
                        start: Optional[str] = None, out_lap: Optional[bool] = None,
                        onboard: Optional[bool] = None, mocap: Optional[str] = None):
    """Defaults, the file, then --lowlevel, --policy, --onboard, --mocap, --start, --out-lap and
    --v-max (controller.run_build: the same rules and messages as the API's). With `plant`: the
    low level and the pose source checked against it (and its policy file loaded)."""
    from controller.params import ParamsError
    from controller.run_build import build_run_params

    try:
        return build_run_params(params_file=params_file, v_max=v_max, lowlevel=lowlevel, policy=policy, start=start,
                                out_lap=out_lap, onboard=onboard, mocap=mocap, plant=plant)
    except ParamsError as exc:
        fail(str(exc))


def load_track_checked(track_path: Path, params):
    from controller.track.check import load_raceable_track
    from controller.track.geometry import TrackError

    try:
        trk = load_raceable_track(track_path, params.vehicle.robot_width_m)
    except TrackError as exc:
        fail(str(exc))
    return trk


def load_inputs(track_path: Path, params_file: Optional[Path], v_max: Optional[float],
                raceline_file: Optional[Path], quiet: bool, plant: Optional[str] = None,
                lowlevel: Optional[str] = None, policy: Optional[str] = None,
                start: Optional[str] = None, out_lap: Optional[bool] = None,
                onboard: Optional[bool] = None, mocap: Optional[str] = None):
    """(params, track, raceline): the raceline from a file, or computed once and cached; the
    parameters as load_params_checked gives them."""
    from controller.raceline.solve import RacelineError
    from controller.raceline.cache import cached_raceline
    from controller.raceline.files import load_raceline_json

    params = load_params_checked(params_file, v_max, plant, lowlevel, policy, start, out_lap, onboard, mocap)
    trk = load_track_checked(track_path, params)
    try:
        if raceline_file is not None:
            rl = load_raceline_json(raceline_file)
        else:
            if not quiet:
                typer.echo("raceline: loading from cache or optimizing ...", err=True)
            rl = cached_raceline(trk, params)
    except RacelineError as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"cannot read raceline: {exc}")
    return params, trk, rl


def summary_table(doc: dict) -> str:
    """The run's laps and the paper's metrics as text."""
    from rich.console import Console
    from rich.table import Table

    from controller.laps import METRIC_LABELS

    s = doc["summary"]
    meta = doc["meta"]
    console = Console(record=True, width=100, file=io.StringIO())
    start = f"{meta.get('start', 'flying')} start" + (", after an untimed out-lap" if meta.get("out_laps") else "")
    console.print(f"[bold]{meta['label']}[/bold] on {meta['track']}: {s.get('completed_laps', 0)} timed laps "
                  f"({start}), {meta['status']}")
    laps = Table()
    laps.add_column("Lap", justify="right")
    laps.add_column("Time [s]", justify="right")
    for lp in doc["laps"]:
        laps.add_row(str(lp["lap"]), f"{lp['time_s']:.3f}")
    console.print(laps)
    metrics = Table()
    metrics.add_column("Metric")
    metrics.add_column("Value", justify="right")
    for key, label in METRIC_LABELS.items():
        val = s.get(key)
        metrics.add_row(label, "-" if val is None else f"{val:.3f}")
    ms = s.get("mpc_solve_ms") or {}
    if ms.get("median") is not None:
        metrics.add_row("MPC solve median / p99 / max [ms]", f"{ms['median']:.2f} / {ms['p99']:.2f} / {ms['max']:.2f}")
    metrics.add_row("Deadline misses / solve failures", f"{s.get('deadline_misses', 0)} / {s.get('solve_failures', 0)}")
    metrics.add_row("Lift-offs / rollovers / off-track", f"{s.get('lift_offs', 0)} / {s.get('rollovers', 0)} / {s.get('off_tracks', 0)}")
    metrics.add_row("Raceline lap time [s]", f"{meta['raceline_lap_time_s']:.3f}")
    console.print(metrics)
    return console.export_text()
