"""`rollrace robot-sim`: a simulated Go2-W behind the robot's DDS interface (for `--plant go2w`)."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from typing import Annotated, Optional

import typer

from rollrace.cli.common import fail


def robot_sim(
    track: Annotated[Path, typer.Option("--track", "-t", help="Stand the robot at this track's start line.")] = Path("tracks/l_track.json"),
    robot_model: Annotated[Optional[Path], typer.Option("--robot-model", help="Go2-W MJCF (default: ours).")] = None,
    domain: Annotated[int, typer.Option("--domain", help="DDS domain (the real robot's is 0).")] = 1,
    interface: Annotated[str, typer.Option("--interface", help="Network interface to bind.")] = "lo",
    duration: Annotated[Optional[float], typer.Option("--duration", help="Stop after this many seconds (default: Ctrl-C).")] = None,
    params_file: Annotated[Optional[Path], typer.Option("--params", help="TOML/JSON parameter overrides.")] = None,
    priority: Annotated[str, typer.Option("--priority", help="realtime: a higher share of the CPU (nice -10, best "
                                          "effort), as the robot's firmware has; normal: as any process.")] = "realtime",
) -> None:
    """Serve rt/lowstate and rt/rollrace/mocap from MuJoCo and obey rt/lowcmd, on the wall clock.

    Then drive it from another shell: rollrace run --plant go2w --clock realtime --params F,
    where F sets dds.domain = 1 and dds.interface = "lo" (TOML table dds).
    """
    from controller.params import ParamsError, load_params
    from controller.robot.go2w_model import ModelError
    from controller.track.geometry import TrackError, load_track

    try:
        params = load_params(params_file)
        trk = load_track(track)
    except (ParamsError, TrackError) as exc:
        fail(str(exc))
    except OSError as exc:
        fail(f"cannot read {track}: {exc.strerror}")
    if robot_model is not None and not robot_model.is_file():
        fail(f"robot model not found: {robot_model}")
    if priority not in ("realtime", "normal"):
        fail(f"unknown --priority {priority!r} (use realtime or normal)")
    from controller.link.sim import Go2WSimServer
    # A nice level, not SCHED_FIFO: a simulator that falls behind steps flat out to catch up,
    # and at FIFO it would starve the controller it serves on a small machine.
    from controller.service.run import raise_nice

    try:
        sim = Go2WSimServer(params, model_path=str(robot_model) if robot_model else None, domain=domain,
                            interface=interface, start=(float(trk.x[0]), float(trk.y[0]), float(trk.psi[0])))
    except ModelError as exc:
        fail(str(exc))
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    typer.echo(f"robot-sim: Go2-W at the start of {trk.name} on DDS domain {domain}, interface {interface}, "
               f"{raise_nice() if priority == 'realtime' else 'normal'} scheduling; Ctrl-C stops", err=True)
    stats = sim.run(duration_s=duration, stop=stop)
    typer.echo(f"robot-sim: {stats['steps']} steps, {stats['commands']} commands taken, "
               f"{stats['rejected']} rejected (CRC/head), {stats['late_steps']} late steps, "
               f"kept {stats['kept_up']:.0%} of the wall clock", err=True)


def register(app: typer.Typer) -> None:
    app.command("robot-sim")(robot_sim)
