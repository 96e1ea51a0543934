"""The run on ROS 2 (controller.link.ros2_bridge): the four topics with ROS 2's types, read by our
own cyclonedds reader during a lockstep run, by a real rclpy node on Fast DDS, and switched on
from the API.

Domains 91-94 are these tests' own (test_link_safety 20-40, test_go2w_dds 41-89,
test_controller_service 99, test_onboard 140-149), so no other test, nor a robot or ROS 2 on
the default domain 0, is on them. Rates are judged on the stamps (the run's clock), never on
the wall clock.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from dds_domains import BLOCKS
from support import api_client, wait_until

from controller.link import ros2_msgs as m
from controller.link.ros2_bridge import Ros2Bridge, command, odometry, path
from controller.link.ros2_topics import COMMAND, LTR, ODOM, PLAN, ros2_on, ros_domain_id
from controller.mpc.worker import Plan
from controller.params import Params, to_dict
from controller.plants.pose import euler_to_quat, trunk_state

HERE = Path(__file__).resolve().parent
RUN_DOMAIN, RCLPY_DOMAIN, API_DOMAIN, CLI_DOMAIN = BLOCKS["ros2_bridge"]
TOKEN = "ros2-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def reader_qos():
    from cyclonedds.qos import Policy, Qos

    return Qos(Policy.Reliability.Reliable(max_blocking_time=0), Policy.History.KeepAll)


class Listener:
    """Our own reader of the four topics, on `domain` over loopback, with ROS 2's names."""

    def __init__(self, domain: int):
        from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from controller.link.dds import participant

        self.dp = participant(domain, "lo")
        self.types = {ODOM: m.Odometry_, PLAN: m.Path_, LTR: m.Float64_, COMMAND: m.Vector3Stamped_}
        self.readers = {name: DataReader(self.dp, Topic(self.dp, m.ros_topic(name), typ), qos=reader_qos())
                        for name, typ in self.types.items()}
        self.got = {name: [] for name in self.types}
        self.pub_reader = BuiltinDataReader(self.dp, BuiltinTopicDcpsPublication, qos=reader_qos())
        self.pubs: dict[str, str] = {}

    def take(self) -> dict:
        for name, r in self.readers.items():
            self.got[name] += [s for s in r.take(N=100000) if isinstance(s, self.types[name])]
        return self.got

    def publications(self) -> dict[str, str]:
        """{DDS topic: type name} of the writers this domain has seen (the discovery data)."""
        for p in self.pub_reader.take(N=1000):
            if getattr(p, "topic_name", None):
                self.pubs[p.topic_name] = p.type_name
        return self.pubs


def rate_hz(stamps) -> float:
    """Messages per second of the run's clock, from their stamps."""
    s = np.asarray(sorted(stamps), float)
    return (len(s) - 1) / (s[-1] - s[0])


# --------------------------------------------------------------------------- the messages


def test_ros2_names_domain_and_the_default_plants(monkeypatch):
    assert m.ros_topic("/rollrace/odom") == "rt/rollrace/odom"
    assert m.Odometry_.__idl_typename__ == "nav_msgs::msg::dds_::Odometry_"
    assert m.Quaternion_().w == 1.0 and len(m.PoseWithCovariance_().covariance) == 36
    for t in (0.0, 1.25, -0.5, 1.7e9 + 0.02):
        st = m.time_msg(t)
        assert 0 <= st.nanosec < 1_000_000_000 and m.time_s(st) == pytest.approx(t, abs=1e-6)
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    assert ros_domain_id() == 0
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert ros_domain_id() == 42
    monkeypatch.setenv("ROS_DOMAIN_ID", "lab")
    with pytest.raises(ValueError, match="ROS_DOMAIN_ID"):
        ros_domain_id()
    assert ros2_on(None, "go2w") and not ros2_on(None, "bicycle") and ros2_on(True, "mujoco")
    assert not ros2_on(False, "go2w")


def test_odometry_is_the_state_as_the_mocap_conversion_reads_it_back():
    """The pose and twist written are those that controller.plants.pose turns back into the
    MPC's state (its inverse), so the frames and signs are the project's own."""
    z = dict(x=1.5, y=-2.0, psi=2.9, psi_dot=0.7, theta=-0.12, theta_dot=0.4, v=2.5, beta=0.08)
    msg = odometry(m.time_msg(3.0), *z.values())
    assert (msg.header.frame_id, msg.child_frame_id) == ("world", "base")
    q = msg.pose.pose.orientation
    assert [q.w, q.x, q.y, q.z] == pytest.approx(list(euler_to_quat(z["theta"], 0.0, z["psi"])), abs=1e-12)
    w, x, y, zz = q.w, q.x, q.y, q.z
    rot = np.array([[1 - 2 * (y * y + zz * zz), 2 * (x * y - w * zz), 2 * (x * zz + w * y)],
                    [2 * (x * y + w * zz), 1 - 2 * (x * x + zz * zz), 2 * (y * zz - w * x)],
                    [2 * (x * zz - w * y), 2 * (y * zz + w * x), 1 - 2 * (x * x + y * y)]])
    lin, ang = msg.twist.twist.linear, msg.twist.twist.angular
    v_world = rot @ np.array([lin.x, lin.y, lin.z])
    back = trunk_state([msg.pose.pose.position.x, msg.pose.pose.position.y, 0.0], [w, x, y, zz], v_world,
                       [ang.x, ang.y, ang.z], psi_prev=z["psi"])
    # trunk_state's v is the forward speed, v cos(beta), of the model's speed v at slip beta
    want = [z["x"], z["y"], z["psi"], z["psi_dot"], z["theta"], z["theta_dot"], z["v"] * math.cos(z["beta"]), z["beta"]]
    assert list(back) == pytest.approx(want, abs=1e-9)
    assert v_world[2] == pytest.approx(0.0, abs=1e-12)  # the model drives on the ground plane


def test_path_and_command_messages():
    Z = np.zeros((4, 8))
    Z[:, 0], Z[:, 1], Z[:, 2] = [0, 1, 2, 3], [5, 6, 7, 8], [0.0, 0.1, 0.2, 0.3]
    p = path(10.0, Z, 0.1)
    assert p.header.frame_id == "world" and m.time_s(p.header.stamp) == pytest.approx(10.0)
    assert [ps.pose.position.x for ps in p.poses] == [0, 1, 2, 3]
    assert [m.time_s(ps.header.stamp) for ps in p.poses] == pytest.approx([10.0, 10.1, 10.2, 10.3])
    c = command(m.time_msg(1.0), 0.5, -1.0, 2.0)
    assert c.header.frame_id == "base" and (c.vector.x, c.vector.y, c.vector.z) == (0.5, -1.0, 2.0)


# --------------------------------------------------------------------------- (a) a lockstep run


class _Pipe:
    """The run process's pipe end, as a list (drive() in this process)."""

    def __init__(self):
        self.sent = []

    def send(self, msg) -> None:
        self.sent.append(msg)


def test_a_lockstep_bicycle_run_publishes_the_four_topics_at_their_rates(l_raceline, monkeypatch):
    """drive() as a server run process drives it (RunSpec ros2=True), 3 s of simulated time; our
    own reader on the ROS 2 domain gets every message: the state of every telemetry sample, the
    LTR, the command every 0.1 s and each plan, with ROS 2's type names on the wire."""
    from controller.raceline.files import raceline_to_dict
    from controller.run_process import Outbox, RunSpec
    from controller.run_process.run import drive

    monkeypatch.setenv("ROS_DOMAIN_ID", str(RUN_DOMAIN))
    listener = Listener(RUN_DOMAIN)
    params = to_dict(Params())
    params["dds"] = dict(params["dds"], interface="lo")
    spec = RunSpec(run_id=1, track=json.loads((HERE.parent / "tracks" / "l_track.json").read_text()),
                   track_name="L-track", raceline=raceline_to_dict(l_raceline), params=params, plant="bicycle",
                   laps=1, seed=3, max_time_s=3.0, ros2=True)
    pipe = _Pipe()
    outbox = Outbox(pipe, max_live=100000).start()
    result = drive(spec, outbox, threading.Event())
    outbox.close()
    assert result["status"] == "timeout"  # max_time_s: a short run on purpose
    stats = result["summary"]["ros2"]
    assert stats["domain"] == RUN_DOMAIN and stats["dropped"] == 0 and stats["failed"] == 0, stats

    got = listener.take()
    pubs = listener.publications()
    assert pubs["rt/rollrace/odom"] == "nav_msgs::msg::dds_::Odometry_"
    assert pubs["rt/rollrace/plan"] == "nav_msgs::msg::dds_::Path_"
    assert pubs["rt/rollrace/ltr"] == "std_msgs::msg::dds_::Float64_"
    assert pubs["rt/rollrace/command"] == "geometry_msgs::msg::dds_::Vector3Stamped_"
    for name, msgs in got.items():
        assert len(msgs) == stats["published"][name] > 0, name

    # The telemetry as the run stored it, and the live view's plans.
    cols: dict[str, list] = {}
    for msg in pipe.sent:
        if msg["type"] in ("lap", "tail"):
            for c, vals in msg["samples"].items():
                cols.setdefault(c, []).extend(vals)
    t = np.asarray(cols["t"])
    odom, ltr, cmd, plans = got[ODOM], got[LTR], got[COMMAND], got[PLAN]
    assert len(odom) == len(t) == len(ltr)  # one per 50 Hz sample
    stamps = np.array([m.time_s(o.header.stamp) for o in odom])
    offset = stamps - t  # "wall" stamps: the run's t = 0 on the wall clock, plus t
    assert np.ptp(offset) < 1e-6 and abs(offset[0] - time.time()) < 600
    for i in (0, len(t) // 2, len(t) - 1):
        o = odom[i]
        assert (o.pose.pose.position.x, o.pose.pose.position.y) == (cols["x"][i], cols["y"][i])
        q = o.pose.pose.orientation
        assert [q.w, q.x, q.y, q.z] == pytest.approx(list(euler_to_quat(cols["theta"][i], 0, cols["psi"][i])), abs=1e-12)
        assert o.twist.twist.angular.x == cols["theta_dot"][i]
        assert ltr[i].data == cols["ltr"][i]
    cmd_t = np.array([m.time_s(c.header.stamp) for c in cmd]) - offset[0]
    for c, tc in zip(cmd, cmd_t):
        i = int(round(tc / 0.02))
        assert t[i] == pytest.approx(tc, abs=1e-6)
        assert (c.vector.x, c.vector.y, c.vector.z) == (cols["a_x_cmd"][i], cols["m_psi_cmd"][i], cols["m_theta_cmd"][i])
    live = [msg for msg in pipe.sent if msg["type"] == "plan"]
    assert len(plans) == len(live)
    for p, lv in zip(plans, live):
        assert m.time_s(p.header.stamp) - offset[0] == pytest.approx(lv["t"], abs=1e-6)
        assert [ps.pose.position.x for ps in p.poses] == pytest.approx(lv["x"], abs=1e-12)
        node_t = [m.time_s(ps.header.stamp) for ps in p.poses]
        assert np.diff(node_t) == pytest.approx(np.full(len(node_t) - 1, Params().mpc.dt), abs=1e-6)

    rates = {name: rate_hz([m.time_s(x.header.stamp) for x in msgs]) for name, msgs in
             ((ODOM, odom), (COMMAND, cmd), (PLAN, plans))}
    rates[LTR] = len(ltr) / (len(odom) / rates[ODOM])  # Float64 has no stamp: one per odometry sample
    print("simulated-time rates [Hz]:", {k: round(float(v), 3) for k, v in rates.items()}, "messages:", stats["published"])
    assert rates[ODOM] == pytest.approx(50.0, rel=1e-3) and rates[LTR] == pytest.approx(50.0, rel=1e-3)
    assert rates[COMMAND] == pytest.approx(10.0, rel=1e-3)
    assert 9.0 <= rates[PLAN] <= 10.0 + 1e-6  # a failed solve gives no plan


def test_the_loop_never_waits_when_the_publisher_falls_behind():
    """A burst far beyond the queue: the callbacks return at once, the oldest items are dropped
    and counted, and what went out is the newest."""
    with Ros2Bridge(0.1, domain=RUN_DOMAIN, interface="lo", queue_max=8) as bridge:
        row = dict(t=0.0, x=0.0, y=0.0, psi=0.0, psi_dot=0.0, theta=0.0, theta_dot=0.0, v=1.0, beta=0.0, ltr=0.1,
                   a_x_cmd=0.0, m_psi_cmd=0.0, m_theta_cmd=0.0)
        t0 = time.perf_counter()
        for k in range(5000):
            bridge.on_sample(dict(row, t=0.02 * k))
        per_call_us = (time.perf_counter() - t0) / 5000 * 1e6
    stats = bridge.stats()
    sent = sum(stats["published"].values())
    assert stats["dropped"] > 0 and sent + stats["dropped"] == 5000 + 5000 + 1000
    assert per_call_us < 1000  # a queue append, not a DDS write (loose: a loaded machine)


# --------------------------------------------------------------------------- (b) a real ROS 2 node


@pytest.fixture(scope="module")
def ros2_python() -> str:
    """The ROS 2 venv's python (tests/ros2_venv.sh makes it once, cached; CI's .ci/run first)."""
    exe = os.environ.get("ROLLRACE_ROS2_PYTHON")
    if exe:
        return exe
    out = subprocess.run(["bash", str(HERE / "ros2_venv.sh")], capture_output=True, text=True, timeout=600)
    if out.returncode != 0:
        pytest.skip(f"no ROS 2 node here: tests/ros2_venv.sh could not install rclpy: {out.stderr.strip()[-400:]}")
    return out.stdout.strip().splitlines()[-1]


def _row(t: float) -> dict:
    """A telemetry row whose every value says its time, so a message can be checked alone."""
    return dict(t=t, x=1.0 + t, y=-2.0 + 0.5 * t, psi=0.3 + 0.1 * t, psi_dot=0.4, theta=-0.05, theta_dot=0.2,
                v=2.0, beta=0.1, ltr=0.25 + t, a_x_cmd=0.5 + t, m_psi_cmd=-1.0 - t, m_theta_cmd=2.0 * t)


def test_a_ros2_node_on_fast_dds_receives_odometry_path_float64_and_vector3stamped(ros2_python, tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("CYCLONEDDS", "ROS_", "RMW_"))}
    env.update(ROS_DOMAIN_ID=str(RCLPY_DOMAIN), RMW_IMPLEMENTATION="rmw_fastrtps_cpp", ROS_LOG_DIR=str(tmp_path))
    node = subprocess.Popen([ros2_python, str(HERE / "ros2_listener.py"), "--count", "3", "--timeout", "60"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert node.stdout.readline().strip() == "ready", node.stderr.read()
        n_nodes = 6
        with Ros2Bridge(0.1, domain=RCLPY_DOMAIN, interface="lo", stamps="sim") as bridge:
            k, t0 = 0, time.monotonic()
            while node.poll() is None and time.monotonic() - t0 < 60:  # until it has 3 of each
                t = round(0.02 * k, 9)
                if k % 5 == 0:
                    Z = np.array([[_row(t)["x"] + j, 0.1 * j, 0.05 * j, 0, 0, 0, 0, 0] for j in range(n_nodes)])
                    bridge.on_plan(Plan(t=t, U=np.zeros((n_nodes - 1, 3)), Z=Z, solve_ms=1.0, seq=k + 1))
                bridge.on_sample(_row(t))
                k += 1
                time.sleep(0.02)
        out, err = node.communicate(timeout=30)
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
    assert node.returncode == 0, f"the ROS 2 node did not get 3 of each topic: {err[-2000:]}"
    got: dict[str, list] = {}
    for line in out.splitlines():
        msg = json.loads(line)
        got.setdefault(msg.pop("topic"), []).append(msg)
    for o in got["odom"]:
        r = _row(round(o["stamp"], 6))
        assert (o["frame_id"], o["child_frame_id"], o["covariance_n"]) == ("world", "base", 36)
        assert o["position"] == pytest.approx([r["x"], r["y"], 0.0], abs=1e-9)
        assert o["orientation"] == pytest.approx(list(euler_to_quat(r["theta"], 0, r["psi"])), abs=1e-9)
        assert o["angular"][0] == pytest.approx(r["theta_dot"])
        assert o["linear"][0] == pytest.approx(r["v"] * math.cos(r["beta"]))
    for p in got["plan"]:
        r = _row(round(p["stamp"], 6))
        assert p["frame_id"] == "world" and len(p["poses"]) == n_nodes
        assert [ps[0] for ps in p["poses"]] == pytest.approx([p["stamp"] + 0.1 * j for j in range(n_nodes)], abs=1e-6)
        assert [ps[1] for ps in p["poses"]] == pytest.approx([r["x"] + j for j in range(n_nodes)], abs=1e-9)
    for c in got["command"]:
        r = _row(round(c["stamp"], 6))
        assert c["frame_id"] == "base"
        assert c["vector"] == pytest.approx([r["a_x_cmd"], r["m_psi_cmd"], r["m_theta_cmd"]], abs=1e-9)
        assert round(c["stamp"] / 0.1, 6) % 1 == 0  # on the 10 Hz grid
    sent_ltr = {round(0.25 + 0.02 * i, 9) for i in range(k)}
    assert all(round(x["data"], 9) in sent_ltr for x in got["ltr"])


# --------------------------------------------------------------------------- (c) the CLI and the API


def test_rollrace_run_ros2_publishes_and_reports_it(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    from rollrace.cli import app

    params = tmp_path / "lo.toml"
    params.write_text('[dds]\ninterface = "lo"\n')  # the bridge takes the robot link's interface
    args = ["run", "--laps", "1", "--ros2", "--json", "--params", str(params)]
    monkeypatch.setenv("ROS_DOMAIN_ID", "lab")
    bad = CliRunner().invoke(app, args)
    assert bad.exit_code == 2 and "ROS_DOMAIN_ID must be an integer" in bad.output
    monkeypatch.setenv("ROS_DOMAIN_ID", str(CLI_DOMAIN))
    listener = Listener(CLI_DOMAIN)
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    stats = json.loads(res.stdout[res.stdout.index("{"):])["summary"]["ros2"]
    got = listener.take()
    assert stats["domain"] == CLI_DOMAIN and stats["dropped"] == 0
    assert {name: len(msgs) for name, msgs in got.items()} == stats["published"]
    assert stats["published"][ODOM] > 5 * stats["published"][COMMAND] - 5 > 0




@pytest.fixture(scope="module")
def client(tmp_path_factory):
    yield from api_client(tmp_path_factory, TOKEN, max_concurrent_runs=1)


def test_post_runs_with_ros2_publishes_the_run_and_says_so_in_its_summary(client, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(API_DOMAIN))  # the run process inherits it
    listener = Listener(API_DOMAIN)
    tid = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")
    body = {"track_id": tid, "plant": "bicycle", "laps": 1, "params": {"dds": {"interface": "lo"}}}
    assert client.post("/api/runs", json={**body, "ros2": "loud"}, headers=AUTH).status_code == 422
    ids = {}
    for ros2 in (True, None):  # None: the bicycle's default, off
        r = client.post("/api/runs", json={**body, **({"ros2": ros2} if ros2 is not None else {})}, headers=AUTH)
        assert r.status_code == 202, r.text
        ids[ros2] = r.json()["id"]
    for rid in ids.values():
        wait_until(lambda: client.get(f"/api/runs/{rid}").json()["status"] not in ("queued", "running"), 300,
                   f"run {rid} to end", step=0.1)
    on, off = (client.get(f"/api/runs/{ids[k]}").json() for k in (True, None))
    assert on["status"] == off["status"] == "completed"
    stats = on["summary"]["ros2"]
    assert stats["domain"] == API_DOMAIN and stats["failed"] == 0
    assert stats["published"]["/rollrace/odom"] > 0 and stats["published"]["/rollrace/plan"] > 0
    assert "ros2" not in off["summary"]
    # Another process's writer: matched once discovery is done, so the first few may be missed.
    wait_until(lambda: len(listener.take()[ODOM]) > 0, 10, "odometry from the run process")
    assert isinstance(listener.got[ODOM][0], m.Odometry_)
