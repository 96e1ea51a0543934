"""Motion capture in, from a real client's view: our NatNet 4.1 server (robot-sim --mocap natnet)
judged by the real `natnet` client from PyPI over loopback UDP, multicast and unicast; the mocap
sources (natnet, ros2, dds) and the --mocap parser.

Each test takes free UDP ports and its own DDS domain (tests/dds_domains.py), so tests running in parallel
and a developer's robot-sim (ports 1510/1511, domain 1) never answer one another.
"""

import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from natnet import NatNetClient
from dds_domains import domains
from support import kept_up_or_skip

from controller.link.mocap import MocapError, open_source
from controller.link.mocap_feed import MocapFeed
from controller.link.mocap_spec import MocapSpec, MocapSpecError, parse_mocap
from controller.link.natnet_sim import NatNetConfig, NatNetServer
from controller.params import Params, with_overrides

ROOT = Path(__file__).resolve().parents[1]
_DOMAINS = domains("mocap_natnet")
NOISE_M, NOISE_RAD = 0.001, 0.001


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def natnet_config(multicast=True, **kw) -> NatNetConfig:
    return NatNetConfig(command_port=free_port(), data_port=free_port(),
                        multicast_group="239.255.42.99" if multicast else None, **kw)


def spec_of(cfg: NatNetConfig, body="go2w") -> str:
    mode = "" if cfg.multicast_group else ",mode=unicast"
    return f"natnet:127.0.0.1:{body},command_port={cfg.command_port},data_port={cfg.data_port}{mode}"


def angle_between(q1, q2) -> float:
    return 2.0 * math.acos(min(1.0, abs(float(np.dot(q1, q2)))))


class Pump:
    """Our server fed on the wall clock at 500 Hz with a known trajectory (a robot turning on
    the spot while it drives a circle), the exact pose kept for each frame sent."""

    def __init__(self, server: NatNetServer):
        self.server, self.truth = server, {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    @staticmethod
    def pose(t):
        yaw = 0.8 * t
        return (np.array([1.0 + math.cos(yaw), 2.0 + math.sin(yaw), 0.30]),
                np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]))

    def _run(self):
        t0, k = time.monotonic(), 0
        while not self._stop.is_set():
            t = k * 0.002
            pos, quat = self.pose(t)
            if self.server.publish(t, pos, quat):
                self.truth[round(t, 6)] = (pos, quat)
            k += 1
            time.sleep(max(0.0, t0 + k * 0.002 - time.monotonic()))

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2.0)
        self.server.close()


# --------------------------------------------------------------------------- the parser


def test_mocap_spec_strings():
    assert parse_mocap("dds") == MocapSpec("dds")
    s = parse_mocap("natnet:192.168.1.10")
    assert (s.server, s.rigid_body, s.multicast, s.command_port, s.data_port) == ("192.168.1.10", "go2w", True, 1510, 1511)
    s = parse_mocap("natnet:motive.lab:7,mode=unicast,local=10.0.0.2,command_port=2000")
    assert (s.server, s.rigid_body, s.multicast, s.local, s.command_port) == ("motive.lab", 7, False, "10.0.0.2", 2000)
    assert parse_mocap(str(s)) == s  # the canonical string parses back to the same spec
    s = parse_mocap("ros2:mocap/go2w/pose,domain=3")
    assert (s.topic, s.ros_domain()) == ("/mocap/go2w/pose", 3)
    assert parse_mocap(str(s)) == s
    bad = {
        "": "empty",
        "vicon:1.2.3.4": "unknown source 'vicon'",
        "dds:x": "dds takes nothing after it",
        "natnet:": "no server",
        "natnet:1.2.3.4:go2w,mode=broadcast": "mode 'broadcast' must be multicast or unicast",
        "natnet:1.2.3.4,command_port=70000": "command_port '70000' must be a port",
        "natnet:1.2.3.4,group=10.0.0.1": "not a multicast address",
        "natnet:1.2.3.4,local=nowhere": "local 'nowhere' is not an IPv4 address",
        "natnet:1.2.3.4,speed=3": "unknown option 'speed'",
        "natnet:1.2.3.4,mode": "must be KEY=VALUE",
        "natnet:a b": "not an IPv4 address or a host name",
        "ros2:": "no topic",
        "ros2:/mocap/9go2w": "is not a ROS 2 name",
        "ros2:/pose,domain=300": "must be a DDS domain id",
    }
    for text, why in bad.items():
        with pytest.raises(MocapSpecError, match=why) as err:
            parse_mocap(text)
        assert "\n" not in str(err.value) and str(err.value).startswith(f"--mocap {text!r}")


# --------------------------------------------------------------------------- the real client, raw


@pytest.mark.parametrize("multicast", [True, False], ids=["multicast", "unicast"])
@pytest.mark.realtime
def test_the_real_natnet_client_decodes_our_server(multicast):
    cfg = natnet_config(multicast)
    frames, models = [], []
    with Pump(NatNetServer(cfg)) as pump:
        client = NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                              multicast_address="239.255.42.99", command_port=cfg.command_port,
                              data_port=cfg.data_port, use_multicast=multicast)
        client.on_data_frame_received_event.handlers.append(frames.append)
        client.on_data_description_received_event.handlers.append(models.append)
        client.connect(5.0)
        info = client.server_info
        client.run_async()
        client.request_modeldef()
        time.sleep(1.5)
        client.shutdown()
    assert info.application_name == "rollrace robot-sim"
    assert info.nat_net_protocol_version.components == (4, 1, 0, 0)
    assert len(models) == 1
    (rb,) = models[0].rigid_bodies
    assert (rb.name, rb.id_num, len(rb.markers)) == ("go2w", 1, 4)
    assert [m.name for m in models[0].marker_sets] == ["go2w"]
    assert len(frames) > 100, len(frames)  # 100 Hz for ~1.5 s, from whenever the client listened
    numbers = [f.prefix.frame_number for f in frames]
    assert numbers == list(range(numbers[0], numbers[0] + len(numbers)))  # none lost on loopback
    errs_p, errs_a = [], []
    for f in frames:
        (body,) = f.rigid_bodies
        assert body.id_num == 1 and body.tracking_valid is True
        pos, quat = pump.truth[round(f.suffix.timestamp, 6)]  # the frame's stamp: its simulated time
        x, y, z, w = body.rot
        errs_p.append(np.asarray(body.pos) - pos)
        errs_a.append(angle_between((w, x, y, z), quat))
        assert len(f.labeled_markers) == 4 and len(f.marker_sets[0].marker_pos_list) == 4
        # the markers sit on the body: within the pattern's size of its position
        assert all(np.linalg.norm(np.asarray(m.pos) - pos) < 0.2 for m in f.labeled_markers)
    std = np.std(np.array(errs_p), axis=0)
    assert np.all(np.abs(np.mean(errs_p, axis=0)) < 0.5 * NOISE_M)  # no bias
    assert np.all((0.7 * NOISE_M < std) & (std < 1.3 * NOISE_M)), std  # the stated noise
    # the rotation angle of 3 axes of N(0, s) noise: its RMS is sqrt(3) s
    assert np.sqrt(np.mean(np.square(errs_a))) == pytest.approx(math.sqrt(3) * NOISE_RAD, rel=0.3)
    stamps = np.array([f.suffix.timestamp for f in frames])
    assert np.allclose(np.diff(stamps), 0.01, atol=1e-6)  # 100 Hz of the server's time


# --------------------------------------------------------------------------- the source


@pytest.mark.parametrize("multicast,body", [(True, "go2w"), (False, "1")], ids=["multicast-by-name", "unicast-by-id"])
@pytest.mark.realtime
def test_natnet_source_delivers_poses_at_the_stated_rate(multicast, body):
    cfg = natnet_config(multicast)
    with Pump(NatNetServer(cfg)) as pump:
        src = open_source(spec_of(cfg, body), timeout_s=10.0)
        try:
            assert src.body_name == "go2w"
            first = None
            t_end = time.monotonic() + 2.0
            while time.monotonic() < t_end:
                p = src.newest()
                first = first or p
                time.sleep(0.003)
            last = src.latest()
        finally:
            src.close()
    assert first is not None and last.frame > first.frame
    wall = last.received - first.received
    rate = (last.frame - first.frame) / wall
    # The pump is a thread on a busy machine: judge the delivered rate against the share of the
    # wall clock its stamps kept (a machine too slow for that skips, saying so).
    kept = kept_up_or_skip((last.stamp - first.stamp) / wall, "the NatNet pump")
    print(f"\nNatNet poses delivered: {rate:.1f} per second of wall time, the pump kept {kept:.0%} ({src.where()})")
    assert 80 * kept < rate < 120
    assert src.counts["invalid"] == src.counts["lost"] == src.counts["errors"] == 0
    pos, quat = pump.truth[round(last.stamp, 6)]
    assert np.linalg.norm(last.position - pos) < 6 * NOISE_M
    assert angle_between(last.quaternion, quat) < 8 * NOISE_RAD


@pytest.mark.realtime
def test_natnet_source_drops_and_counts_frames_with_tracking_invalid():
    cfg = natnet_config()
    with Pump(NatNetServer(cfg)) as pump:
        with open_source(spec_of(cfg), timeout_s=10.0) as src:
            time.sleep(0.3)
            assert src.newest() is not None
            pump.server.set_tracking(False)
            time.sleep(0.1)
            src.newest()  # whatever was in flight
            n_poses = src.counts["poses"]
            time.sleep(0.5)
            assert src.newest() is None and src.counts["poses"] == n_poses
            assert src.counts["invalid"] >= 40  # ~50 frames at 100 Hz, each counted and dropped
            pump.server.set_tracking(True)
            time.sleep(0.3)
            assert src.newest() is not None


@pytest.mark.realtime
def test_natnet_source_sees_a_frozen_and_a_silent_server():
    cfg = natnet_config()
    with Pump(NatNetServer(cfg)) as pump:
        with open_source(spec_of(cfg), timeout_s=10.0) as src:
            time.sleep(0.3)
            pump.server.freeze()
            time.sleep(0.1)
            src.newest()
            time.sleep(0.3)
            p = src.newest()
            assert p is not None  # frames keep coming ...
            time.sleep(0.1)
            assert src.newest().stamp == p.stamp  # ... all of the same instant
            pump.server.silence()
            time.sleep(0.1)
            src.newest()
            time.sleep(0.3)
            assert src.newest() is None


@pytest.mark.realtime
def test_natnet_source_says_what_is_wrong():
    cfg = natnet_config()
    t0 = time.monotonic()
    with pytest.raises(MocapError, match=r"no NatNet server answered at 127\.0\.0\.1:\d+ within 1\.0 s"):
        open_source(spec_of(cfg), timeout_s=1.0)
    assert time.monotonic() - t0 < 3.0
    with Pump(NatNetServer(cfg)):
        with pytest.raises(MocapError, match=r"no rigid body named 'spot' \(it has: go2w \(id 1\)\)"):
            open_source(spec_of(cfg, "spot"), timeout_s=5.0)
        with pytest.raises(MocapError, match=r"no rigid body with id 9"):
            open_source(spec_of(cfg, "9"), timeout_s=5.0)


# --------------------------------------------------------------------------- robot-sim --mocap natnet


@pytest.mark.realtime
def test_robot_sim_streams_natnet_beside_its_dds_topics():
    """The CLI as a lab runs it; the workstation's feed reads the standing robot through NatNet
    (pose at the start line, estimated speed ~0) while the DDS MocapState_ keeps coming."""
    from controller.link.mocap import DdsMocapSource
    from controller.track.geometry import load_track

    cfg = natnet_config()
    domain = next(_DOMAINS)
    exe = str(Path(sys.executable).with_name("rollrace"))
    sim = subprocess.Popen([exe, "robot-sim", "--mocap", "natnet", "--natnet-command-port", str(cfg.command_port),
                            "--natnet-data-port", str(cfg.data_port), "--domain", str(domain), "--duration", "30",
                            "--priority", "normal"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    try:
        feed = MocapFeed.open(spec_of(cfg), timeout_s=20.0)
        dds = DdsMocapSource(MocapSpec("dds"), domain=domain, interface="lo")
        dds.open(5.0)
        try:
            t_end, samples, dds_n = time.monotonic() + 3.0, [], 0
            while time.monotonic() < t_end:
                m = feed.newest()
                if m is not None:
                    samples.append(m)
                dds_n += dds.newest() is not None
                time.sleep(0.003)
            # the fault hooks: SIGUSR1 freezes the stream (frames go on, one instant), SIGUSR2 stops it
            sim.send_signal(signal.SIGUSR1)
            time.sleep(0.3)
            feed.newest()
            frozen = []
            for _ in range(30):
                time.sleep(0.01)
                frozen.append(feed.newest())
            sim.send_signal(signal.SIGUSR2)
            time.sleep(0.3)
            feed.newest()
            time.sleep(0.3)
            silent = feed.newest()
            dds_after = 0
            for _ in range(20):
                time.sleep(0.01)
                dds_after += dds.newest() is not None
        finally:
            feed.close()
            dds.close()
    finally:
        sim.terminate()
        _, err = sim.communicate(timeout=20)
    assert "NatNet 4.1 on 127.0.0.1" in err, err
    assert sim.returncode == 0, err
    trk = load_track(ROOT / "tracks" / "l_track.json")
    rate = (len(samples) - 1) / (samples[-1].stamp - samples[0].stamp)
    print(f"\nrobot-sim NatNet: {len(samples)} poses in 3 s of wall time, {rate:.1f} Hz of simulated time")
    assert rate == pytest.approx(100.0, rel=0.05) and len(samples) > 200
    last = samples[-1]
    assert math.hypot(last.position[0] - trk.x[0], last.position[1] - trk.y[0]) < 0.05
    # standing, and the estimator says so: the speed's noise (0.024 m/s an axis) averages out
    assert np.linalg.norm(np.mean([m.velocity[:2] for m in samples[-100:]], axis=0)) < 0.02
    assert dds_n > 100  # the DDS mocap topic is still there
    stamps = {m.stamp for m in frozen if m is not None}
    assert len([m for m in frozen if m is not None]) > 10 and len(stamps) == 1
    assert silent is None and dds_after > 5  # NatNet silent, DDS on


@pytest.mark.realtime
def test_robot_sim_rejects_bad_natnet_options():
    exe = str(Path(sys.executable).with_name("rollrace"))
    for args, why in ((["--mocap", "vicon"], "unknown --mocap 'vicon'"),
                      (["--mocap", "natnet", "--mocap-rate-hz", "0"], "NatNet rate 0.0 Hz must be in (0, 1000]"),
                      (["--mocap", "natnet", "--natnet-group", "10.1.1.1"], "not a multicast address"),
                      (["--mocap", "natnet", "--mocap-rate-hz", "600"], "above the simulator's step rate (500 Hz)")):
        out = subprocess.run([exe, "robot-sim", "--duration", "0.1", *args], cwd=ROOT, capture_output=True, text=True,
                             timeout=120)
        assert out.returncode == 2 and why in out.stderr, out.stderr


# --------------------------------------------------------------------------- ROS 2 and DDS sources


def test_ros2_pose_source_reads_posestamped_with_ros2_naming():
    from controller.link.dds import Stream, participant
    from controller.link.ros2_msgs import Header_, Point_, Pose_, PoseStamped_, Quaternion_, time_msg

    domain = next(_DOMAINS)
    src = open_source(f"ros2:/mocap/go2w/pose,domain={domain},interface=lo")
    writer = Stream(participant(domain, "lo"), "rt/mocap/go2w/pose", PoseStamped_, write=True)
    assert writer.topic.typename == "geometry_msgs::msg::dds_::PoseStamped_"
    got = None
    t_end = time.monotonic() + 10.0
    while got is None and time.monotonic() < t_end:
        writer.write(PoseStamped_(header=Header_(stamp=time_msg(12.25), frame_id="world"),
                                  pose=Pose_(position=Point_(1.0, 2.0, 0.3), orientation=Quaternion_(0.0, 0.0, 0.6, 0.8))))
        time.sleep(0.02)
        got = src.newest()
    assert got is not None, "no PoseStamped arrived"
    assert got.stamp == pytest.approx(12.25) and src.frame_id == "world"
    assert np.allclose(got.position, (1.0, 2.0, 0.3)) and np.allclose(got.quaternion, (0.8, 0.0, 0.0, 0.6))
    writer.write(PoseStamped_(pose=Pose_(orientation=Quaternion_(0.0, 0.0, 0.0, 0.0))))  # no orientation at all
    t_end = time.monotonic() + 5.0
    while src.counts["invalid"] == 0 and time.monotonic() < t_end:
        src.newest()
        time.sleep(0.01)
    assert src.counts["invalid"] == 1


@pytest.fixture(scope="module")
def ros2_python() -> str:
    """The ROS 2 venv's python (tests/ros2_venv.sh makes it once, cached)."""
    exe = os.environ.get("ROLLRACE_ROS2_PYTHON")
    if exe:
        return exe
    out = subprocess.run(["bash", str(ROOT / "tests" / "ros2_venv.sh")], capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        pytest.skip(f"no ROS 2 node here: tests/ros2_venv.sh could not install rclpy: {out.stderr.strip()[-400:]}")
    return out.stdout.strip().splitlines()[-1]


@pytest.mark.slow
def test_ros2_source_reads_a_real_ros2_publisher(ros2_python, tmp_path):
    """rclpy on Fast DDS publishing PoseStamped (reliable, as a mocap driver): our best-effort
    cyclonedds reader matches it and reads every field right."""
    domain = next(_DOMAINS)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CYCLONEDDS", "ROS_", "RMW_"))}
    env.update(ROS_DOMAIN_ID=str(domain), RMW_IMPLEMENTATION="rmw_fastrtps_cpp", ROS_LOG_DIR=str(tmp_path))
    node = subprocess.Popen([ros2_python, str(ROOT / "tests" / "ros2_pose_talker.py"), "--seconds", "30"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert node.stdout.readline().strip() == "ready", node.stderr.read()
        src = open_source(f"ros2:/mocap/go2w/pose,domain={domain},interface=lo")
        poses, t_end = [], time.monotonic() + 30.0
        while len(poses) < 100 and time.monotonic() < t_end and node.poll() is None:
            p = src.newest()
            if p is not None:
                poses.append(p)
            time.sleep(0.002)
    finally:
        node.kill()
        node.wait()
    assert len(poses) >= 100, f"{len(poses)} poses from the ROS 2 node ({src.counts})"
    for p in poses:
        k = round(p.stamp * 100)
        assert np.allclose(p.position, (k / 100, 1.0, 0.3), atol=1e-9)
        assert np.allclose(p.quaternion, (math.cos(0.005 * k), 0.0, 0.0, math.sin(0.005 * k)), atol=1e-9)
    assert src.frame_id == "world" and src.counts["invalid"] == 0
    rate = (len(poses) - 1) / (poses[-1].received - poses[0].received)
    print(f"\nROS 2 PoseStamped from rclpy: {len(poses)} poses, {rate:.0f} per second of wall time")


@pytest.mark.realtime
def test_dds_feed_reads_robot_sims_mocap_topic():
    from controller.link.sim import Go2WSimServer

    domain = next(_DOMAINS)
    p = with_overrides(Params(), {"dds": {"domain": domain, "interface": "lo"}})
    sim = Go2WSimServer(p, domain=domain, interface="lo", start=(1.0, 2.0, 0.5)).start()
    try:
        feed = MocapFeed.open("dds", domain=domain, interface="lo")
        m = None
        t_end = time.monotonic() + 20.0
        while m is None and time.monotonic() < t_end:
            m = feed.newest()
            time.sleep(0.005)
    finally:
        sim.stop()
    assert m is not None
    assert math.hypot(m.position[0] - 1.0, m.position[1] - 2.0) < 0.02
    assert feed.counts["poses"] >= 1 and feed.state() is not None
