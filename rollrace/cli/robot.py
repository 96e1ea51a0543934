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
    mocap: Annotated[str, typer.Option("--mocap", help="dds: the trunk's pose on rt/rollrace/mocap only; natnet: also "
                                       "as OptiTrack Motive streams it (NatNet 4.1, rigid body go2w, id 1).")] = "dds",
    mocap_rate_hz: Annotated[float, typer.Option("--mocap-rate-hz", help="NatNet frames per second of simulated "
                                                 "time (the paper's OptiTrack: 100).")] = 100.0,
    mocap_noise_m: Annotated[float, typer.Option("--mocap-noise-m", help="NatNet position noise, 1 sigma per axis, in metres.")] = 0.001,
    mocap_noise_rad: Annotated[float, typer.Option("--mocap-noise-rad", help="NatNet orientation noise, 1 sigma per "
                                                   "axis, in radians.")] = 0.001,
    natnet_address: Annotated[str, typer.Option("--natnet-address", help="Interface address the NatNet server binds "
                                                "and multicasts from.")] = "127.0.0.1",
    natnet_command_port: Annotated[int, typer.Option("--natnet-command-port", help="NatNet command port (Motive's default).")] = 1510,
    natnet_data_port: Annotated[int, typer.Option("--natnet-data-port", help="NatNet data port (Motive's default).")] = 1511,
    natnet_group: Annotated[str, typer.Option("--natnet-group", help="Multicast group of the frames; 'unicast': "
                                              "to each connected client instead.")] = "239.255.42.99",
) -> None:
    """Serve rt/lowstate and rt/rollrace/mocap from MuJoCo and obey rt/lowcmd, on the wall clock.

    Then drive it from another shell: rollrace run --plant go2w --clock realtime
    --params F, where F sets dds.domain = 1 and dds.interface = "lo" (TOML table
    dds).

    With --mocap natnet the trunk is streamed over NatNet too, for a workstation
    that reads natnet:127.0.0.1; SIGUSR1 then freezes that stream (the last
    frame repeated, as a hung Motive) and SIGUSR2 silences it, for fault tests
    (the DDS topics go on).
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
    if mocap not in ("dds", "natnet"):
        fail(f"unknown --mocap {mocap!r} (use dds or natnet)")
    natnet = None
    if mocap == "natnet":
        import ipaddress

        from controller.link.natnet_sim import NatNetConfig

        group = None if natnet_group == "unicast" else natnet_group
        if mocap_rate_hz * params.mujoco.timestep_s > 1.0 + 1e-9:  # one frame a physics step at most
            fail(f"--mocap-rate-hz {mocap_rate_hz:g} is above the simulator's step rate "
                 f"({1.0 / params.mujoco.timestep_s:g} Hz)")
        try:
            ipaddress.IPv4Address(natnet_address)
            if group is not None and not ipaddress.IPv4Address(group).is_multicast:
                fail(f"--natnet-group {group!r} is not a multicast address (224.0.0.0/4) or 'unicast'")
            natnet = NatNetConfig(address=natnet_address, command_port=natnet_command_port, data_port=natnet_data_port,
                                  multicast_group=group, rate_hz=mocap_rate_hz, noise_m=mocap_noise_m,
                                  noise_rad=mocap_noise_rad)
        except ValueError as exc:
            fail(str(exc))
    from controller.link.sim import Go2WSimServer
    from controller.link.sim_mocap import Go2WSimMocap
    # A nice level, not SCHED_FIFO: a simulator that falls behind steps flat out to catch up,
    # and at FIFO it would starve the controller it serves on a small machine.
    from controller.run_process.run import raise_nice

    where = dict(model_path=str(robot_model) if robot_model else None, domain=domain, interface=interface,
                 start=(float(trk.x[0]), float(trk.y[0]), float(trk.psi[0])))
    try:
        sim = Go2WSimServer(params, **where) if natnet is None else Go2WSimMocap(params, natnet=natnet, **where)
    except ModelError as exc:
        fail(str(exc))
    except OSError as exc:  # the NatNet ports: taken, or an address not on this machine
        fail(f"cannot serve NatNet on {natnet_address} (ports {natnet_command_port}, {natnet_data_port}): "
             f"{exc.strerror or exc}")
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    if natnet is not None:
        signal.signal(signal.SIGUSR1, lambda *_: sim.natnet.freeze())
        signal.signal(signal.SIGUSR2, lambda *_: sim.natnet.silence())
    typer.echo(f"robot-sim: Go2-W at the start of {trk.name} on DDS domain {domain}, interface {interface}, "
               f"{raise_nice() if priority == 'realtime' else 'normal'} scheduling; Ctrl-C stops", err=True)
    if natnet is not None:
        to = (f"to {natnet.multicast_group}:{natnet_data_port}" if natnet.multicast_group
              else "unicast to each connected client")
        typer.echo(f"robot-sim: NatNet 4.1 on {natnet_address}:{natnet_command_port}, frames {to} at "
                   f"{mocap_rate_hz:g} Hz, noise {mocap_noise_m:g} m / {mocap_noise_rad:g} rad", err=True)
    try:
        stats = sim.run(duration_s=duration, stop=stop)
    finally:
        if natnet is not None:
            sim.close()
    typer.echo(f"robot-sim: {stats['steps']} steps, {stats['commands']} commands taken, "
               f"{stats['rejected']} rejected (CRC/head), {stats['late_steps']} late steps, "
               f"kept {stats['kept_up']:.0%} of the wall clock", err=True)
    if natnet is not None:
        n = sim.natnet.stats
        typer.echo(f"robot-sim: NatNet {n['frames']} frames, {n['connects']} connects, {n['modeldefs']} model "
                   f"requests, {n['send_errors']} send errors", err=True)


def register(app: typer.Typer) -> None:
    app.command("robot-sim")(robot_sim)
