"""The paper's split: the low level on the robot (`rollrace onboard`), plans from the workstation.

Real processes over loopback DDS: `rollrace robot-sim` (MuJoCo behind the robot's interface),
`rollrace onboard` (the policy at 50 Hz, LowCmd_ at 500 Hz) and the workstation's run; each test
on a DDS domain of its own (tests/dds_domains.py: no other test uses them).
"""

import json
import math
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from dds_domains import BLOCKS, domains

from controller.onboard import guard as gd
from controller.onboard.msgs import OnboardPlan, plan_msg, plan_of

ROOT = Path(__file__).resolve().parents[1]
EXE = Path(sys.executable).with_name("rollrace")
_DOMAINS = domains("onboard")


# --------------------------------------------------------------------------- the guard, pure


def test_the_guard_brakes_a_late_plan_then_latches():
    g = gd.on_start(7, 0.0)
    assert gd.on_tick(g, 0.2, None, 0.0, 0.3, 2.0) is g  # no plan yet, inside the timeout: hold
    assert gd.on_tick(g, 0.31, None, 0.0, 0.3, 2.0).mode == gd.BRAKING  # the first plan never came
    g = gd.on_tick(g, 1.0, 0.25, 2.0, 0.3, 2.0)
    assert g.mode == gd.RUNNING
    g = gd.on_tick(g, 1.1, 0.35, 2.0, 0.3, 2.0)
    assert (g.mode, g.v0, g.reason) == (gd.BRAKING, 2.0, "plan_timeout")
    assert gd.brake_speed(g, 1.6, 2.0) == pytest.approx(1.0) and gd.brake_speed(g, 9.0, 2.0) == 0.0
    assert gd.on_tick(g, 1.5, 0.01, 1.2, 0.3, 2.0).mode == gd.BRAKING  # a plan that comes back: still braking
    g = gd.on_tick(g, 2.11, 0.01, 0.02, 0.3, 2.0)  # stopped (1 s at 2 m/s^2)
    assert g.mode == gd.LATCHED
    assert gd.on_tick(g, 5.0, 0.01, 0.0, 0.3, 2.0) is g and gd.on_control(g, 7, "end", 5.0) is g  # latched stays
    stuck = gd.GuardState(gd.BRAKING, 7, 0.0, v0=2.0)
    assert gd.on_tick(stuck, 1.5, None, 1.9, 0.3, 2.0).mode == gd.BRAKING
    assert gd.on_tick(stuck, 2.21, None, 1.9, 0.3, 2.0).mode == gd.LATCHED  # not slowing down: damped anyway


def test_an_estop_latches_at_once_and_an_end_is_for_its_run():
    g = gd.on_start(3, 0.0)
    assert gd.on_control(g, 4, "end", 1.0) is g  # another run's end
    assert gd.on_control(g, 3, "end", 1.0).mode == gd.IDLE
    assert gd.on_control(g, 99, "estop", 1.0).mode == gd.LATCHED  # any e-stop stops whatever runs


def test_a_plan_message_round_trips_and_a_broken_one_is_refused():
    U, Z = np.arange(35 * 3).reshape(35, 3) * 0.01, np.arange(36 * 8).reshape(36, 8) * 0.01
    p = plan_of(plan_msg(5, 12, 100.0, 0.1, U, Z))
    assert isinstance(p, OnboardPlan) and p.seq == 12 and np.array_equal(p.U, U) and np.array_equal(p.Z, Z)
    u, z = p.command_at(100.25)
    assert np.array_equal(u, U[2]) and np.array_equal(z, Z[3])
    assert np.allclose(p.state_at(100.25), 0.5 * (Z[2] + Z[3]))
    assert np.array_equal(p.command_at(200.0)[0], U[-1])  # held past its end
    assert plan_of(plan_msg(5, 1, 0.0, 0.1, U, Z[:-1])) is None
    bad = U.copy()
    bad[0, 0] = math.nan
    assert plan_of(plan_msg(5, 1, 0.0, 0.1, bad, Z)) is None


# --------------------------------------------------------------------------- a small install


@pytest.mark.slow
def test_the_onboard_side_imports_no_heavy_package(tmp_path):
    """What the robot's computer imports for a policy run: no MuJoCo, CasADi, torch, server."""
    from dataclasses import asdict

    from controller.params import Params
    from controller.robot import go2w_model as gm
    from controller.robot.legs import LegGeometry

    model = gm.load_model(None, Params().go2w)
    geometry = LegGeometry.from_model(model, Params().go2w.stance)
    facts = tmp_path / "robot.json"
    facts.write_text(json.dumps({"geometry": asdict(geometry), "tau_max": gm.torque_limits(model).tolist()}))
    code = f"""
import json, sys
from controller.onboard.msgs import read_config, run_config
from controller.onboard.runner import Onboard
from controller.link.plant import Go2WDDSPlant
from controller.lowlevel.factory import make_lowlevel
from controller.params import Params, to_dict, with_overrides
from controller.robot.legs import LegGeometry
d = json.load(open({str(facts)!r}))
g = LegGeometry(**{{k: tuple(v) if isinstance(v, list) else v for k, v in d["geometry"].items()}})
params, geometry, tau = read_config(run_config(to_dict(with_overrides(Params(), {{"lowlevel": {{"kind": "policy"}}}})), g, d["tau_max"]))
ll = make_lowlevel(params, geometry, tau)
import rollrace.cli  # the command line the robot starts it with
from rollrace.cli import onboard
import importlib.metadata as md
heavy = ("torch", "mujoco", "casadi", "fastapi", "sqlalchemy", "ray", "scipy", "matplotlib", "server", "webui", "viser")
tops = {{m.split(".")[0] for m in sys.modules}} - set(sys.stdlib_module_names) - {{"controller", "rollrace", "__main__"}}
dists = sorted({{d.lower().replace("_", "-") for t in tops for d in md.packages_distributions().get(t, [t])}})
print(json.dumps({{"lowlevel": type(ll).__name__, "pulled": [m for m in heavy if m in sys.modules],
                  "onnxruntime": "onnxruntime" in sys.modules, "dists": dists}}))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert {k: got[k] for k in ("lowlevel", "pulled", "onnxruntime")} == {
        "lowlevel": "PolicyLowLevel", "pulled": [], "onnxruntime": True}
    # every distribution it imported is in requirements-onboard.txt, or one of theirs
    import importlib.metadata as md
    import re

    listed = [re.split(r"[<>=\[ ]", ln.strip())[0].lower() for ln in (ROOT / "requirements-onboard.txt").read_text().splitlines()
              if ln.strip() and not ln.startswith("#")]
    allowed = set(listed) | {"setuptools"}  # setuptools: the editable install's import finder
    for name in listed:
        for req in md.requires(name) or []:
            if "extra ==" not in req:
                allowed.add(re.split(r"[<>=!~\[ ;(]", req)[0].lower().replace("_", "-"))
    assert {"numpy", "cyclonedds", "onnxruntime"} <= set(got["dists"])
    extra = [d for d in got["dists"] if d not in allowed and "editable" not in d]
    assert extra == [], f"the on-board side imports {extra}, which requirements-onboard.txt does not bring"


# --------------------------------------------------------------------------- the chain


class _Watch(threading.Thread):
    """The test's own DDS reader of the robot's pose, the plans and the guard events (arrival times)."""

    def __init__(self, domain: int):
        super().__init__(daemon=True)
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from controller.link.dds import Stream, participant
        from controller.link.msgs import MOCAP_TOPIC, MocapState_
        from controller.onboard.msgs import GUARD_TOPIC, PLAN_TOPIC, RELIABLE_QOS, Guard_, Plan_

        dp = participant(domain, "lo")
        self.mocap = Stream(dp, MOCAP_TOPIC, MocapState_, write=False)
        self.plans = Stream(dp, PLAN_TOPIC, Plan_, write=False)
        self.guards = DataReader(dp, Topic(dp, GUARD_TOPIC, Guard_), qos=RELIABLE_QOS)
        self.speed: list[tuple[float, float, float]] = []  # (time, speed, max |roll|, |pitch|)
        self.plan_at: list[float] = []
        self.events: list[tuple[float, str, str]] = []
        self.halt = False

    def run(self):
        from controller.plants.pose import quat_to_euler

        while not self.halt:
            now = time.monotonic()
            m = self.mocap.newest()
            if m is not None:
                roll, pitch, _ = quat_to_euler(m.quaternion)
                self.speed.append((now, math.hypot(m.velocity[0], m.velocity[1]), max(abs(roll), abs(pitch))))
            if self.plans.newest() is not None:
                self.plan_at.append(now)
            for g in self.guards.take(N=16):
                if hasattr(g, "kind"):
                    self.events.append((now, g.kind, g.detail))
            time.sleep(0.001)

    def first(self, kind):
        return next((e for e in self.events if e[1] == kind), None)


def _wait_for_the_robot(watch, timeout_s: float = 60.0) -> None:
    """Until robot-sim streams (its NatNet server starts with it): a loaded machine takes seconds
    to load MuJoCo, and a workstation started before would find no NatNet server."""
    t0 = time.monotonic()
    while not watch.speed and time.monotonic() - t0 < timeout_s:
        time.sleep(0.05)
    assert watch.speed, f"robot-sim did not stream within {timeout_s:.0f} s"
    time.sleep(0.5)


def _params_file(tmp_path, domain, **dds):
    f = tmp_path / "dds.toml"
    body = "".join(f"{k} = {v}\n" for k, v in dds.items())
    f.write_text(f'[dds]\ndomain = {domain}\ninterface = "lo"\nstate_timeout_s = 1.0\nconnect_timeout_s = 20.0\n{body}')
    return f


@pytest.fixture
def robot(tmp_path):
    """robot-sim and `rollrace onboard` on a fresh domain; their logs on teardown."""
    domain = next(_DOMAINS)
    procs = {}
    logs = {name: tmp_path / f"{name}.log" for name in ("sim", "onboard")}
    procs["sim"] = subprocess.Popen([str(EXE), "robot-sim", "--domain", str(domain), "--interface", "lo",
                                     "--duration", "200"], stdout=logs["sim"].open("w"), stderr=subprocess.STDOUT, cwd=ROOT)
    procs["onboard"] = subprocess.Popen([str(EXE), "onboard", "--domain", str(domain), "--interface", "lo", "--runs", "1"],
                                        stdout=logs["onboard"].open("w"), stderr=subprocess.STDOUT, cwd=ROOT)
    watch = _Watch(domain)
    watch.start()
    yield domain, procs, logs, watch
    watch.halt = True
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs.values():
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


def _workstation(tmp_path, domain, laps, **dds):
    out = tmp_path / "run.json"
    args = [str(EXE), "run", "--plant", "go2w", "--clock", "realtime", "--onboard", "--laps", str(laps),
            "--params", str(_params_file(tmp_path, domain, **dds)), "-o", str(out), "--json"]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT), out


@pytest.mark.realtime
def test_the_chain_drives_a_lap_with_the_policy_on_board(robot, tmp_path):
    domain, procs, logs, watch = robot
    ws, out = _workstation(tmp_path, domain, laps=1, plan_timeout_s=1.0)  # a loaded test machine's plans
    stdout, stderr = ws.communicate(timeout=240)
    assert ws.returncode == 0, stderr[-3000:] + logs["onboard"].read_text()[-2000:]
    try:
        procs["onboard"].wait(30)
    except subprocess.TimeoutExpired:
        pytest.fail("the on-board process did not end its run: " + logs["onboard"].read_text()[-2000:])
    log = logs["onboard"].read_text()
    doc = json.loads(out.read_text())
    assert doc["meta"]["params"]["dds"]["onboard"] is True and doc["meta"]["params"]["lowlevel"]["kind"] == "policy"
    assert doc["summary"]["completed_laps"] == 1 and doc["summary"]["rollovers"] == 0
    kinds = [k for _, k, _ in watch.events]
    assert kinds == ["ready", "end", "ended"], watch.events
    ended = json.loads(watch.first("ended")[2])
    assert ended["end"] == "ended" and ended["plans"] > 50 and ended["refused_plans"] == 0
    print(f"on board: lap {doc['laps'][0]['time_s']:.2f} s, plans {ended['plans']}, age at the robot "
          f"{ended['plan_age_ms']}, gap {ended['plan_gap_ms']}")


@pytest.mark.realtime
def test_a_silent_workstation_is_braked_on_board_and_nothing_moves_when_it_returns(robot, tmp_path):
    domain, procs, logs, watch = robot
    timeout_s = 0.5
    ws, out = _workstation(tmp_path, domain, laps=3, plan_timeout_s=timeout_s)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 120 and not (watch.first("ready") and len(watch.plan_at) > 30):
        time.sleep(0.05)
    assert watch.first("ready") and len(watch.plan_at) > 30, logs["onboard"].read_text()
    time.sleep(1.0)  # driving
    ws.send_signal(signal.SIGSTOP)  # the workstation freezes for 2 s: no plan, no e-stop, nothing
    stopped_at = time.monotonic()
    try:
        while time.monotonic() - stopped_at < 10 and not watch.first("stopped"):
            time.sleep(0.02)
        last_plan = max(t for t in watch.plan_at if t <= stopped_at + 0.05)
        brake = watch.first("plan_timeout")
        assert brake is not None and watch.first("stopped") is not None, watch.events
        v_then = max(v for t, v, _ in watch.speed if t <= stopped_at)
        reaction = brake[0] - last_plan
        assert reaction <= timeout_s + 0.2, f"the guard braked {reaction:.3f} s after the last plan"
        time.sleep(max(0.0, stopped_at + 2.0 - time.monotonic()))  # frozen for 2 s in all
    finally:
        ws.send_signal(signal.SIGCONT)
    back = time.monotonic()
    stdout, stderr = ws.communicate(timeout=60)
    time.sleep(max(0.0, back + 2.5 - time.monotonic()))
    # from 1 s after the link is back: damped legs (Kp 0) let the trunk settle onto them for about
    # half a second after the stop, a sag, not a drive; a robot that drove again would by then
    after = [v for t, v, _ in watch.speed if t >= back + 1.0]
    profile = [(round(t - stopped_at, 2), round(v, 2)) for t, v, _ in watch.speed[::25] if t >= stopped_at - 1]
    assert after and max(after) < 0.15, f"the robot moved after the link came back: {max(after):.2f} m/s: {profile}"
    assert max(r for _, _, r in watch.speed) < 1.0  # never rolled over
    assert ws.returncode == 1
    doc = json.loads(out.read_text())
    assert doc["summary"]["status"] == "link_lost" and any("plan_timeout" in e["detail"] for e in doc["events"])
    print(f"guard: braked {reaction * 1e3:.0f} ms after the last plan (timeout {timeout_s} s), from "
          f"{v_then:.2f} m/s; stopped after {watch.first('stopped')[0] - brake[0]:.2f} s")


# --------------------------------------------------------------------------- faults on a split network


def _can_split_network() -> str | None:
    import shutil
    import os

    if os.geteuid() != 0 or not all(shutil.which(c) for c in ("unshare", "nsenter", "ip")):
        return "needs root with unshare, nsenter and ip (network namespaces)"
    return None


@pytest.fixture
def split_network():
    """Two network namespaces joined by a veth pair, as the robot and the workstation are by its
    WiFi: (robot pid, workstation pid, run-in-namespace helper). The robot's own bus is its
    namespace's loopback, which a link fault does not touch."""
    why = _can_split_network()
    if why:
        pytest.skip(why)
    holders = [subprocess.Popen(["unshare", "-n", "sleep", "600"]) for _ in range(2)]
    time.sleep(0.3)
    robot, ws = (str(h.pid) for h in holders)

    def ns(pid, *args):
        return ["nsenter", "-t", pid, "-n", *args]

    try:
        subprocess.run(["ip", "link", "add", "va", "netns", robot, "type", "veth", "peer", "name", "vb", "netns", ws],
                       check=True, capture_output=True)
        for pid, dev, addr in ((robot, "va", "10.77.0.1/24"), (ws, "vb", "10.77.0.2/24")):
            for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "addr", "add", addr, "dev", dev],
                        ["ip", "link", "set", dev, "up"]):
                subprocess.run(ns(pid, *cmd), check=True, capture_output=True)
    except subprocess.CalledProcessError as exc:
        for h in holders:
            h.kill()
        pytest.skip(f"cannot build the split network here: {exc.stderr.decode().strip()}")
    yield robot, ws, ns
    for h in holders:
        h.kill()
        h.wait()


def _events(path):
    out = []
    for line in Path(path).read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass  # the last line, mid-write
    return out


@pytest.mark.parametrize("fault", ["blackout", "sigkill"])
@pytest.mark.realtime
def test_a_link_fault_is_braked_on_board(split_network, tmp_path, fault):
    """A 2 s blackout of the robot's link (its interface down, then up), or the workstation
    killed: the robot brakes within its plan timeout + 0.2 s, never tips, and does not move when
    the link is back; the workstation's run ends link_lost with its file written (blackout)."""
    robot, ws, ns = split_network
    (link, bus), timeout_s = BLOCKS["onboard_split"], 0.5
    watch_file = tmp_path / "watch.jsonl"
    procs = [subprocess.Popen(ns(robot, str(EXE), "robot-sim", "--domain", str(bus), "--interface", "lo",
                                 "--duration", "200"), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT),
             # serving on after the run, as on the robot: its guard words reach the link when it is back
             subprocess.Popen(ns(robot, str(EXE), "onboard", "--domain", str(link), "--interface", "va",
                                 "--robot-domain", str(bus), "--robot-interface", "lo"),
                              stdout=(tmp_path / "onboard.log").open("w"), stderr=subprocess.STDOUT, cwd=ROOT),
             subprocess.Popen(ns(robot, sys.executable, "tests/onboard_watch.py", str(bus), str(link), "va",
                                 str(watch_file), "150"), cwd=ROOT)]
    f = tmp_path / "dds.toml"
    f.write_text(f'[dds]\ndomain = {link}\ninterface = "vb"\nstate_timeout_s = 1.0\nconnect_timeout_s = 25.0\n'
                 f"plan_timeout_s = {timeout_s}\n")
    out = tmp_path / "run.json"
    wsp = subprocess.Popen(ns(ws, str(EXE), "run", "--plant", "go2w", "--clock", "realtime", "--onboard", "--laps", "3",
                              "--params", str(f), "-o", str(out), "--json"),
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 150:
            ev = _events(watch_file) if watch_file.exists() else []
            if any(e.get("guard") == "ready" for e in ev) and sum(e["kind"] == "plan" for e in ev) > 30:
                break
            if wsp.poll() is not None:
                pytest.fail(f"the workstation ended early: {wsp.stderr.read()[-2000:]}")
            time.sleep(0.1)
        else:
            pytest.fail("the run never got going: " + (tmp_path / "onboard.log").read_text()[-2000:])
        time.sleep(1.0)  # driving
        at = time.monotonic()
        if fault == "blackout":
            subprocess.run(ns(robot, "ip", "link", "set", "va", "down"), check=True)
            time.sleep(2.0)
            subprocess.run(ns(robot, "ip", "link", "set", "va", "up"), check=True)
        else:
            wsp.kill()
            time.sleep(2.0)
        back = time.monotonic()
        if fault == "blackout":
            wsp.communicate(timeout=60)
        time.sleep(2.0)
        ev = _events(watch_file)
    finally:
        for p in procs + [wsp]:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs + [wsp]:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
    last_plan = max(e["wall"] for e in ev if e["kind"] == "plan" and e["t"] <= at + 0.02)
    guards = {e["guard"]: e for e in reversed(ev) if e["kind"] == "guard"}
    assert "plan_timeout" in guards and "stopped" in guards, (fault, guards.keys())
    reaction = guards["plan_timeout"]["stamp"] - last_plan  # the robot's word, stamped as it said it
    assert reaction <= timeout_s + 0.2, f"{fault}: the guard braked {reaction:.3f} s after the last plan"
    poses = [e for e in ev if e["kind"] == "pose"]
    assert max(e["tilt"] for e in poses) < 1.0  # never tipped
    after = [e["v"] for e in poses if e["t"] >= back + 1.0]  # past the damped legs' settling
    assert after and max(after) < 0.15, f"{fault}: the robot moved after the link came back ({max(after):.2f} m/s)"
    if fault == "blackout":
        doc = json.loads(out.read_text())
        assert doc["summary"]["status"] == "link_lost"
    print(f"{fault}: braked {reaction * 1e3:.0f} ms after the last plan (timeout {timeout_s} s), "
          f"stopped {guards['stopped']['stamp'] - guards['plan_timeout']['stamp']:.2f} s later; "
          f"max speed after the fault {max(after):.3f} m/s")


# --------------------------------------------------------------------------- the whole chain, through the API


@pytest.mark.realtime
def test_the_whole_chain_through_the_api(tmp_path):
    """robot-sim streaming NatNet + `rollrace onboard` reading it + a run started through the
    server's API (go2w, on board, the pose from NatNet): 2 laps of the L-track from a standing start."""
    import re

    import httpx

    from rollrace.bench.process import free_port, kill, start_server
    from support import kept_up_or_skip

    domain = next(_DOMAINS)
    cmd_port, data_port = free_port(), free_port()
    mocap = f"natnet:127.0.0.1,mode=unicast,command_port={cmd_port},data_port={data_port}"
    sim = subprocess.Popen([str(EXE), "robot-sim", "--domain", str(domain), "--interface", "lo", "--duration", "300",
                            "--mocap", "natnet", "--natnet-group", "unicast", "--natnet-command-port", str(cmd_port),
                            "--natnet-data-port", str(data_port)],
                           stdout=(tmp_path / "sim.log").open("w"), stderr=subprocess.STDOUT, cwd=ROOT)
    onboard = subprocess.Popen([str(EXE), "onboard", "--domain", str(domain), "--interface", "lo", "--runs", "1",
                                "--mocap", mocap], stdout=(tmp_path / "onboard.log").open("w"),
                               stderr=subprocess.STDOUT, cwd=ROOT)
    port, token = free_port(), "chain-token"
    watch = _Watch(domain)
    watch.start()
    _wait_for_the_robot(watch)
    watch.halt = True
    server = start_server(f"sqlite:///{tmp_path / 'chain.db'}", port, token)
    base, auth = f"http://127.0.0.1:{port}", {"Authorization": f"Bearer {token}"}
    try:
        tid = next(t["id"] for t in httpx.get(f"{base}/api/tracks").json() if t["name"] == "L-track")
        body = {"track_id": tid, "plant": "go2w", "realtime": True, "laps": 2, "onboard": True, "mocap": mocap,
                "params": {"dds": {"domain": domain, "interface": "lo",
                                   "connect_timeout_s": 25.0, "state_timeout_s": 1.0, "plan_timeout_s": 1.0}}}
        r = httpx.post(f"{base}/api/runs", json=body, headers=auth, timeout=30)
        assert r.status_code == 202, r.text
        rid = r.json()["id"]
        t0 = time.monotonic()
        while time.monotonic() - t0 < 240:
            run = httpx.get(f"{base}/api/runs/{rid}", timeout=30).json()
            if run["status"] not in ("queued", "running"):
                break
            time.sleep(0.5)
        laps = httpx.get(f"{base}/api/runs/{rid}/laps", timeout=30).json()
        onboard.wait(30)
    finally:
        kill(server)
        for p in (onboard, sim):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
    log = (tmp_path / "onboard.log").read_text()
    kept = re.search(r"kept (\d+)% of the wall clock", (tmp_path / "sim.log").read_text())
    kept_up_or_skip(int(kept.group(1)) / 100 if kept else None)  # judge the controller only if the robot kept up
    assert run["status"] == "completed", (run.get("error"), run.get("summary"), log[-3000:])
    assert run["params"]["dds"]["onboard"] is True and run["params"]["lowlevel"]["kind"] == "policy"  # the paper's
    assert len(laps) == 2 and all(lap["time_s"] > 0 for lap in laps)
    assert "ready" in log and '"end": "ended"' in log
    ended = json.loads(next(ln for ln in log.splitlines() if ": ended (" in ln).split(": ended (", 1)[1][:-1])
    assert ended["plans"] > 100 and ended["refused_plans"] == 0
    print(f"chain: laps {[round(lap['time_s'], 2) for lap in laps]} s, plans {ended['plans']}, age at the robot "
          f"{ended['plan_age_ms']} ms, gap {ended['plan_gap_ms']} ms; robot-sim kept {kept.group(1)}%")


@pytest.mark.realtime
def test_the_api_takes_onboard_and_mocap_for_the_robot_only(tmp_path_factory):
    from support import api_client

    gen = api_client(tmp_path_factory, "ob-token", max_concurrent_runs=1)
    client = next(gen)
    auth = {"Authorization": "Bearer ob-token"}
    try:
        tid = next(t["id"] for t in client.get("/api/tracks").json() if t["name"] == "L-track")
        r = client.post("/api/runs", json={"track_id": tid, "plant": "bicycle", "laps": 1, "onboard": True}, headers=auth)
        assert r.status_code == 422 and "dds.onboard" in r.json()["detail"] and "go2w" in r.json()["detail"]
        r = client.post("/api/runs", json={"track_id": tid, "plant": "go2w", "realtime": True, "laps": 1,
                                           "mocap": "natnet:"}, headers=auth)
        assert r.status_code == 422 and r.json()["detail"].startswith("dds.mocap:"), r.text
        r = client.post("/api/runs", json={"track_id": tid, "plant": "go2w", "realtime": True, "laps": 1, "onboard": True,
                                           "mocap": "natnet:10.0.0.5:go2w",
                                           "params": {"dds": {"domain": next(_DOMAINS), "interface": "lo",
                                                              "connect_timeout_s": 0.5}}}, headers=auth)
        assert r.status_code == 202, r.text
        run = client.get(f"/api/runs/{r.json()['id']}").json()
        assert run["params"]["dds"]["onboard"] is True and run["params"]["dds"]["mocap"] == "natnet:10.0.0.5:go2w"
        assert run["params"]["lowlevel"]["kind"] == "policy"
        client.post("/api/estop")
    finally:
        gen.close()


@pytest.mark.parametrize("fault", ["freeze", "silence"])
@pytest.mark.realtime
def test_a_natnet_stream_that_freezes_or_stops_stops_the_robot(tmp_path, fault):
    """Motive hangs (its last frame repeated) or goes silent while both sides read it: the robot
    stops within the pose timeout (dds.state_timeout_s) + 0.2 s, never tips, does not move again;
    the workstation's run ends link_lost with its file written."""
    import re

    from rollrace.bench.process import free_port

    domain = next(_DOMAINS)
    cmd_port, data_port = free_port(), free_port()
    mocap = f"natnet:127.0.0.1,mode=unicast,command_port={cmd_port},data_port={data_port}"
    state_timeout = 0.5
    sim = subprocess.Popen([str(EXE), "robot-sim", "--domain", str(domain), "--interface", "lo", "--duration", "200",
                            "--mocap", "natnet", "--natnet-group", "unicast", "--natnet-command-port", str(cmd_port),
                            "--natnet-data-port", str(data_port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           cwd=ROOT)
    onboard = subprocess.Popen([str(EXE), "onboard", "--domain", str(domain), "--interface", "lo", "--mocap", mocap],
                               stdout=(tmp_path / "onboard.log").open("w"), stderr=subprocess.STDOUT, cwd=ROOT)
    watch = _Watch(domain)
    watch.start()
    ws, out = None, tmp_path / "run.json"
    try:
        _wait_for_the_robot(watch)
        f = _params_file(tmp_path, domain, plan_timeout_s=1.0)
        f.write_text(f.read_text().replace("state_timeout_s = 1.0", f"state_timeout_s = {state_timeout}"))
        ws = subprocess.Popen([str(EXE), "run", "--plant", "go2w", "--clock", "realtime", "--onboard", "--mocap", mocap,
                               "--laps", "3", "--params", str(f), "-o", str(out), "--json"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120 and not (watch.first("ready") and len(watch.plan_at) > 30):
            time.sleep(0.05)
        if not watch.first("ready"):
            ws.kill()
            pytest.fail("no run: " + ws.communicate()[1][-2000:] + (tmp_path / "onboard.log").read_text()[-1000:])
        time.sleep(1.0)
        sim.send_signal(signal.SIGUSR1 if fault == "freeze" else signal.SIGUSR2)
        at = time.time()
        t_fault = time.monotonic()
        ws.communicate(timeout=60)
        while time.monotonic() - t_fault < 10 and not watch.first("link_lost"):
            time.sleep(0.02)
        time.sleep(2.0)
    finally:
        watch.halt = True
        for p in (ws, onboard, sim):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in (ws, onboard, sim):
            if p is not None:
                try:
                    p.wait(10)
                except subprocess.TimeoutExpired:
                    p.kill()
    # Whichever side noticed first stops the robot: the robot's own pose check (link_lost, damping),
    # or the workstation's, which ends the run ("end": the robot's soft stop begins).
    lost = next((e for e in watch.events if e[1] in ("link_lost", "end")), None)
    assert lost is not None, watch.events
    if lost[1] == "link_lost":
        assert re.search("mocap|NatNet|natnet", lost[2]), lost
    # the robot's word carries no stamp in the watch: its arrival, on loopback, is when it was said
    reaction = lost[0] - t_fault
    assert reaction <= state_timeout + 0.2, f"{fault}: the robot noticed {reaction:.3f} s after the stream {fault}"
    assert max(r for _, _, r in watch.speed) < 1.0
    after = [v for t, v, _ in watch.speed if t >= t_fault + state_timeout + 1.5]
    assert after and max(after) < 0.15, f"{fault}: still moving at {max(after):.2f} m/s"
    doc = json.loads(out.read_text())
    assert doc["summary"]["status"] == "link_lost"
    print(f"natnet {fault}: the robot stopped following {reaction * 1e3:.0f} ms after the stream {fault} "
          f"(timeout {state_timeout} s); its words: {lost[2][:90]}")
