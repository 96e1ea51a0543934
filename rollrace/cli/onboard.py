"""`rollrace onboard`: the process on the robot's computer (the paper's split, docs: README "On the robot")."""

from __future__ import annotations

import signal
from typing import Annotated, Optional

import typer


def onboard(
    domain: Annotated[int, typer.Option("--domain", help="DDS domain of the robot and the workstation (the robot's is 0).")] = 0,
    interface: Annotated[str, typer.Option("--interface", help="Network interface to bind (\"\": cyclonedds' choice; \"lo\" beside robot-sim).")] = "",
    robot_domain: Annotated[Optional[int], typer.Option("--robot-domain", help="DDS domain of the robot's own bus (LowState_, LowCmd_); default: --domain. When it differs the robot's state is relayed to the link.")] = None,
    robot_interface: Annotated[Optional[str], typer.Option("--robot-interface", help="Interface of the robot's own bus (default: --interface).")] = None,
    mocap: Annotated[str, typer.Option("--mocap", help="Where the robot reads its pose: dds (robot-sim's topic, a lab bridge), natnet:SERVER[:RIGID_BODY] or ros2:TOPIC.")] = "dds",
    runs: Annotated[Optional[int], typer.Option("--runs", help="Exit after this many runs (default: serve until Ctrl-C).")] = None,
) -> None:
    """Run the 50 Hz low level on the robot, on plans from the workstation, behind its guards.

    Plans come in from the workstation (rollrace run --plant go2w --onboard),
    LowCmd_ goes out at 500 Hz. The guards: a late plan brakes, an e-stop damps,
    and nothing moves again until a new run starts."""
    from controller.link.mocap_spec import MocapSpecError, parse_mocap
    from controller.onboard.runner import Onboard
    from rollrace.cli.common import fail

    try:
        parse_mocap(mocap)
    except MocapSpecError as exc:
        fail(f"--mocap: {exc}")

    ob = Onboard(domain=domain, interface=interface, log=lambda line: typer.echo(line, err=True),
                 robot_domain=robot_domain, robot_interface=robot_interface, mocap=mocap)
    signal.signal(signal.SIGINT, lambda *_: ob.stop())
    signal.signal(signal.SIGTERM, lambda *_: ob.stop())
    typer.echo(f"onboard: waiting for runs on DDS domain {domain}" + (f", interface {interface}" if interface else "")
               + "; Ctrl-C stops", err=True)
    ob.serve(max_runs=runs)


def register(app: typer.Typer) -> None:
    app.command("onboard")(onboard)
