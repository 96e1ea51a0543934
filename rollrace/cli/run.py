"""`rollrace run`: drive laps on a plant with roll ON or OFF and report the paper's metrics."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from rollrace.cli.common import fail, print_json
from rollrace.cli.setup import LOWLEVEL_HELP, OUT_LAP_HELP, POLICY_HELP, START_HELP, load_inputs, run_counts, summary_table, v_max_option


def register(app: typer.Typer) -> None:
    @app.command("run")
    def run_cmd(
        track: Path = typer.Option(Path("tracks/l_track.json"), "--track", "-t", help="Track JSON/CSV file."),
        plant: str = typer.Option("bicycle", "--plant", "-p", help="Plant: bicycle, fourwheel, mujoco, or go2w (the robot over DDS; --clock realtime)."),
        robot_model: Optional[Path] = typer.Option(None, "--robot-model", help="Go2-W MJCF for the mujoco plant, or the go2w plant's geometry (default: ours)."),
        roll: str = typer.Option("on", "--roll", help="Active roll control: on or off."),
        laps: int = typer.Option(10, "--laps", "-n", help="Laps to drive (1-100)."),
        seed: int = typer.Option(0, "--seed", help="Seed for plant and sensor noise."),
        v_max: Optional[float] = typer.Option(None, "--v-max", help="Speed limit v_max in m/s (default: params, 3.0)."),
        v_max_old: Optional[float] = typer.Option(None, "--vmax", hidden=True),
        params_file: Optional[Path] = typer.Option(None, "--params", help="TOML/JSON parameter overrides."),
        raceline_file: Optional[Path] = typer.Option(None, "--raceline", help="Raceline JSON (default: computed and cached)."),
        roll_model: Optional[str] = typer.Option(None, "--roll-model", help="Bicycle plant roll: suspension (default) or paper."),
        lowlevel: Optional[str] = typer.Option(None, "--lowlevel", help=LOWLEVEL_HELP),
        policy: Optional[str] = typer.Option(None, "--policy", help=POLICY_HELP),
        start: Optional[str] = typer.Option(None, "--start", help=START_HELP),
        out_lap: Optional[bool] = typer.Option(None, "--out-lap/--no-out-lap", help=OUT_LAP_HELP),
        clock: str = typer.Option("lockstep", "--clock", help="lockstep (as fast as possible) or realtime."),
        ros2: Optional[bool] = typer.Option(None, "--ros2/--no-ros2", help=ROS2_HELP),
        mocap: Optional[str] = typer.Option(None, "--mocap", help="go2w: where the trunk's pose comes from: dds (our topic, "
                                            "the default), natnet:SERVER[:RIGID_BODY] (OptiTrack) or ros2:TOPIC "
                                            "(PoseStamped); params dds.mocap."),
        onboard: bool = typer.Option(False, "--onboard", help="go2w: the paper's split, the low level on the robot "
                                     "(`rollrace onboard` there; the shipped policy unless --lowlevel says), plans "
                                     "sent from here (params dds.onboard)."),
        output: Optional[Path] = typer.Option(None, "--output", "-o", help="Write the full run (samples included) here."),
        plans: bool = typer.Option(False, "--plans", help="Keep the MPC's plans (its predicted paths, 10 Hz) in the -o file: "
                                   "the horizon of its .mcap report."),
        as_json: bool = typer.Option(False, "--json", help="Print one JSON object instead of a table."),
    ) -> None:
        """Drive LAPS laps of TRACK on PLANT, roll ON or OFF, and print lap times and metrics."""
        from controller.loop import run_laps
        from controller.registry import make_plant
        from controller.runfile import run_document, write_run

        from controller.params import ParamsError
        from controller.plants.base import PlantError
        from controller.registry import check_plant_options
        from controller.run_inputs import parse_on_off

        try:
            roll_on = parse_on_off(roll, "--roll")
            check_plant_options(plant, roll_model, str(robot_model) if robot_model else None)
        except ParamsError as exc:
            fail(str(exc))
        laps, seed = run_counts(laps, seed)
        if onboard and plant != "go2w":
            fail(f"--onboard drives the real robot's on-board side: use it with --plant go2w, not {plant}")
        if plans and output is None:
            fail("--plans keeps the MPC's plans in the run file: give -o FILE too")
        if clock not in ("lockstep", "realtime"):
            fail(f"unknown clock '{clock}' (use lockstep or realtime)")
        params, trk, rl = load_inputs(track, params_file, v_max_option(v_max, v_max_old), raceline_file,
                                      quiet=as_json, plant=plant, lowlevel=lowlevel, policy=policy,
                                      start=start, out_lap=out_lap, onboard=True if onboard else None, mocap=mocap)
        try:
            plant_obj = make_plant(plant, params, seed=seed, roll_model=roll_model,
                                   robot_model=str(robot_model) if robot_model else None)
        except (ValueError, PlantError) as exc:  # PlantError: a pose source that does not answer
            fail(str(exc))
        kept: list | None = [] if plans else None  # the plans, as the live stream sends them
        bridge = _ros2_bridge(ros2, plant, params)
        try:
            result = _drive(run_laps, trk, rl, plant_obj, params, roll_on, laps, clock, seed, quiet=as_json,
                            bridge=bridge, plans=kept)
        except (PlantError, ValueError) as exc:  # a robot that does not answer, a clock it cannot run on
            fail(str(exc))
        finally:
            ros2_stats = bridge.close() if bridge is not None else None
        if ros2_stats is not None:
            result.summary["ros2"] = ros2_stats
        doc = run_document(result, track=trk, raceline=rl, plant=plant, roll=roll_on, seed=seed, params=params,
                           clock=clock, roll_model=getattr(plant_obj, "roll_model", None))
        if kept is not None:
            doc["plans"] = kept
        if output is not None:
            try:
                write_run(doc, output)
            except OSError as exc:
                fail(f"cannot write {output}: {exc.strerror}")
        if as_json:
            print_json({"laps": doc["laps"], "summary": doc["summary"], "status": result.status})
        else:
            typer.echo(summary_table(doc))
            if output is not None:
                typer.echo(f"run written to {output}")
        if result.status not in ("completed",):
            raise typer.Exit(1)


ROS2_HELP = ("Publish the run on ROS 2 (/rollrace/odom, /plan, /ltr, /command) on ROS_DOMAIN_ID; "
             "default: on for the go2w plant, off for the simulators.")


def _ros2_bridge(flag: Optional[bool], plant: str, params):
    """The run's ROS 2 publisher when --ros2 (or the plant's default) asks for one, else None."""
    from controller.link.ros2_topics import ros2_on

    if not ros2_on(flag, plant):
        return None
    from controller.link.ros2_bridge import Ros2Bridge

    try:
        return Ros2Bridge(params.mpc.dt, interface=params.dds.interface)
    except ValueError as exc:  # ROS_DOMAIN_ID that is no domain id
        fail(str(exc))


def _drive(run_laps, trk, rl, plant_obj, params, roll_on, laps, clock, seed, quiet: bool, bridge=None,
           plans: list | None = None):
    """The run with its laps shown on stderr as they complete (a bar in a terminal, else a line
    per lap, with the ETA); nothing under --json. With a bridge, the run goes out on ROS 2 too;
    with `plans`, each MPC plan is appended to it as the live stream sends it ({"t", "x", "y"})."""
    from controller.jsonsafe import clean
    from rollrace.cli.progress import Progress

    def on_plan(plan) -> None:
        if plans is not None:
            plans.append({"t": plan.t, "x": clean(plan.Z[:, 0]), "y": clean(plan.Z[:, 1])})
        if bridge is not None:
            bridge.on_plan(plan)

    with Progress("run", laps, "laps", quiet=quiet) as progress:
        return run_laps(trk, rl, plant_obj, params, roll=roll_on, laps=laps, clock=clock, seed=seed,
                        on_lap=progress.on_lap(f"roll {'ON' if roll_on else 'OFF'}", laps),
                        on_sample=bridge.on_sample if bridge else None,
                        on_plan=on_plan if bridge is not None or plans is not None else None)
