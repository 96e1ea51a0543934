"""The Go2-W over DDS: message layout and CRC, and the plant driving `robot-sim` over loopback.

Real cyclonedds on the loopback interface, a real MuJoCo robot behind it, on the wall clock.
Each test uses its own DDS domain so a developer's running robot-sim cannot answer it.
"""

import dataclasses
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from controller.loop import run_laps
from controller.robot.legs import JointTargets, lean_leg_angles
from controller.mpc.solver import MPC
from controller.params import Params, with_overrides
from controller.link import msgs
from controller.plants.base import PlantError
from controller.link.plant import Go2WDDSPlant
from controller.link.sim import Go2WSimServer, command_ok, targets_from_lowcmd
from dds_domains import domains
from support import kept_up_or_skip

_DOMAINS = domains("go2w_dds")
ROOT = Path(__file__).resolve().parents[1]
# Link time-outs sized for a loaded machine (the product's defaults, 3 s / 0.25 s, are for a
# robot on a quiet lab network): a busy test machine can leave the plant's thread unscheduled
# for a good fraction of a second. The link's timing itself is a benchmark: `rollrace bench dds`.
STATE_TIMEOUT_S = 2.0
CONNECT_TIMEOUT_S = 20.0


def params_on(domain: int, **dds) -> Params:
    dds = {"state_timeout_s": STATE_TIMEOUT_S, "connect_timeout_s": CONNECT_TIMEOUT_S, **dds}
    return with_overrides(Params(), {"dds": {"domain": domain, "interface": "lo", **dds}})


def crc_bitwise(words: np.ndarray) -> int:
    """The firmware's CRC as documented: per 32-bit word, MSB first, poly 0x04C11DB7."""
    crc = 0xFFFFFFFF
    for w in (int(x) for x in words):
        for bit in range(31, -1, -1):
            top = crc & 0x80000000
            crc = (crc << 1) & 0xFFFFFFFF
            if top:
                crc ^= 0x04C11DB7
            if (w >> bit) & 1:
                crc ^= 0x04C11DB7
    return crc


def a_command(seed=0) -> msgs.LowCmd_:
    rng = np.random.default_rng(seed)
    return msgs.lowcmd_from_targets(rng.uniform(-1, 1, 12), rng.uniform(-5, 5, 16), rng.uniform(0, 100, 16),
                                    rng.uniform(0, 5, 16))


# --------------------------------------------------------------------------- messages


def test_crc_is_the_firmwares_word_crc():
    assert msgs.crc32_words(b"123456789") == 0x0376E6E7  # CRC-32/MPEG-2 check value
    cmd = a_command()
    words = np.frombuffer(msgs.pack_lowcmd(cmd)[:-4], dtype="<u4")
    assert len(words) == 202 and msgs.LOWCMD_C_SIZE == 812
    assert cmd.crc == crc_bitwise(words)


def test_the_packed_command_is_the_c_struct_layout():
    cmd = a_command(1)
    raw = msgs.pack_lowcmd(cmd)
    assert raw[:4] == bytes([0xFE, 0xEF, 0xFF, 0])
    # motor 0 starts at byte 24 (after head, flags, sn, version, bandwidth and 2 pad bytes)
    mode, q, dq, tau, kp, kd = struct.unpack_from("<B3x5f", raw, 24)
    m = cmd.motor_cmd[0]
    assert mode == msgs.MODE_PD and np.allclose([q, dq, tau, kp, kd], [m.q, m.dq, m.tau, m.kp, m.kd], rtol=1e-6)
    assert struct.unpack_from("<I", raw, 808)[0] == cmd.crc


def test_a_changed_or_corrupted_command_fails_the_check():
    cmd = a_command(2)
    assert command_ok(cmd)
    bad = dataclasses.replace(cmd, motor_cmd=[dataclasses.replace(m) for m in cmd.motor_cmd])
    bad.motor_cmd[3].kp += 1.0
    assert not msgs.crc_ok(bad) and not command_ok(bad)
    assert not command_ok(dataclasses.replace(cmd, level_flag=0xEE))


def test_messages_survive_the_wire_format():
    cmd = a_command(3)
    back = msgs.LowCmd_.deserialize(cmd.serialize())
    assert back.crc == cmd.crc and msgs.crc_ok(back)
    state = msgs.LowState_(tick=123, foot_force=[10, 20, 30, 40])
    assert msgs.LowState_.deserialize(state.serialize()).foot_force == [10, 20, 30, 40]


def test_targets_go_through_a_command_unchanged():
    q, qd = np.linspace(-1, 1, 12), np.linspace(-20, 20, 16)
    kp, kd = np.r_[np.full(12, 100.0), np.zeros(4)], np.full(16, 4.0)
    t = targets_from_lowcmd(msgs.lowcmd_from_targets(q, qd, kp, kd))
    assert np.allclose(t.q_des, q, atol=1e-6) and np.allclose(t.qd_des, qd, atol=1e-5)
    assert np.allclose(t.kp, kp) and np.allclose(t.kd, kd)
    off = targets_from_lowcmd(msgs.LowCmd_())  # every slot off: no torque at all
    assert not off.kp.any() and not off.kd.any()


# --------------------------------------------------------------------------- the link


def test_no_robot_is_a_clear_error_not_a_hang():
    plant = Go2WDDSPlant(params_on(next(_DOMAINS), connect_timeout_s=1.0))
    t0 = time.monotonic()
    with pytest.raises(PlantError, match="no LowState on rt/lowstate and no mocap .* within 1.0 s"):
        plant.reset()
    waited = time.monotonic() - t0
    assert 1.0 <= waited < 30.0  # waited the time-out, then gave up (the bound only catches a hang)


@pytest.fixture()
def link():
    domain = next(_DOMAINS)
    p = params_on(domain, stand_s=0.3)
    sim = Go2WSimServer(p, domain=domain, interface="lo", start=(1.0, 2.0, 0.5)).start()
    plant = Go2WDDSPlant(p)
    yield p, sim, plant
    sim.stop()


@pytest.mark.realtime
def test_the_plant_measures_the_robots_clock_against_the_wall_clock(link):
    p, sim, plant = link
    assert plant.kept_up() is None  # no run yet
    robot0, wall0 = sim.plant.t, time.monotonic()  # the run begins after reset: bounds from above
    plant.reset()
    assert (plant.stats["robot_s"], plant.stats["wall_s"]) == (0.0, 0.0) and plant.kept_up() is None
    ll = plant.make_lowlevel(p)
    stand = JointTargets(q_des=lean_leg_angles(0.0, plant.geometry, p.model_based.knee_margin),
                         qd_des=np.zeros(16), kp=ll.kp, kd=ll.kd)
    t_run = time.monotonic()
    while time.monotonic() - t_run < 0.5:
        plant.step(stand, p.plant.dt)
        time.sleep(p.plant.dt)
    st = plant.stats
    assert 0.0 < st["robot_s"] <= sim.plant.t - robot0  # the mocap stamps: the robot's own time
    assert 0.0 < st["wall_s"] <= time.monotonic() - wall0
    assert plant.kept_up() == pytest.approx(st["robot_s"] / st["wall_s"])


@pytest.mark.realtime
def test_reset_stands_the_robot_where_it_is(link):
    p, sim, plant = link
    plant.reset()
    z = plant.state
    assert z[0] == pytest.approx(1.0, abs=0.02) and z[1] == pytest.approx(2.0, abs=0.02)
    assert z[2] == pytest.approx(0.5, abs=0.02) and abs(z[4]) < 0.05
    q, _ = plant.joint_state()
    stance = lean_leg_angles(0.0, plant.geometry, p.model_based.knee_margin)
    assert np.allclose(q[:12], stance, atol=0.1)
    loads = plant.wheel_loads()
    assert loads is not None and np.sum(loads) == pytest.approx(plant.mass * 9.81, rel=0.1)
    assert sim.stats["commands"] > 50 and sim.stats["rejected"] == 0


@pytest.mark.realtime
def test_the_sim_ignores_a_command_with_a_bad_crc(link):
    p, sim, plant = link
    plant.reset()
    cmd = msgs.lowcmd_from_targets(np.zeros(12), np.zeros(16), np.zeros(16), np.zeros(16))  # limp
    cmd.crc ^= 1
    before = sim.stats["rejected"]
    for _ in range(100):
        plant._send(cmd)
        time.sleep(0.002)
    time.sleep(0.05)
    assert sim.stats["rejected"] - before > 50
    z = plant.state
    assert abs(z[4]) < 0.05 and sim.plant.data.qpos[sim.plant.base_q + 2] > 0.3  # still standing


@pytest.mark.realtime
def test_end_run_leaves_the_robot_damped(link):
    p, sim, plant = link
    plant.reset()
    assert sim._target.kp[:12].all()  # standing: position control
    plant.end_run()
    time.sleep(0.05)
    assert not sim._target.kp.any() and sim._target.kd.all()  # the last command: damping only


@pytest.mark.parametrize("lowlevel", ["model", "policy"])
@pytest.mark.realtime
def test_closed_loop_over_dds_drives_the_l_track(l_track, l_raceline, lowlevel):
    """The whole hierarchy against `rollrace robot-sim` in its own process, as on the lab network,
    with either low level (policy: the shipped go2w_rl, taught standing starts for this)."""
    domain = next(_DOMAINS)
    p = with_overrides(params_on(domain), {"lowlevel": {"kind": lowlevel}})
    exe = str(Path(sys.executable).with_name("rollrace"))
    sim = subprocess.Popen([exe, "robot-sim", "--domain", str(domain), "--duration", "60"], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        plant = Go2WDDSPlant(p)
        from controller.lowlevel.policy import PolicyLowLevel
        assert isinstance(plant.make_lowlevel(p), PolicyLowLevel) == (lowlevel == "policy")
        with pytest.raises(ValueError, match="wall clock"):
            run_laps(l_track, l_raceline, plant, p, laps=1, clock="lockstep")
        res = run_laps(l_track, l_raceline, plant, p, roll=True, laps=1, clock="realtime", mpc=MPC(p, roll=True),
                       max_time_s=4.0)
    finally:
        sim.send_signal(signal.SIGINT)
        _, err = sim.communicate(timeout=30)
    s = res.samples
    why = f"{res.status} {res.events} {err.strip()} link {plant.stats}"
    # The robot runs on its own wall clock in another process: on a loaded machine it falls behind
    # (the controller is not to blame). Judge the drive against the robot seconds it had.
    kept = kept_up_or_skip(plant.kept_up())
    print(f"closed loop over DDS ({lowlevel}): the simulated robot kept {kept:.0%} of the wall clock")
    assert res.status == "timeout" and res.summary["rollovers"] == 0, why
    assert s["progress_m"][-1] > 2.5 * kept, why  # ~4 m in 4 s of the robot's time from a standing start
    assert np.max(np.abs(s["cte"])) < 0.5, why
    assert np.all(np.isfinite(s["load_fr"])) and np.mean(s["load_fr"]) > 10.0, why
    assert plant.stats["commands"] > 1000 and plant.stats["states"] > 1000, plant.stats
    assert sim.returncode == 0 and " 0 rejected" in err, err


@pytest.mark.realtime
def test_a_silent_robot_ends_the_run_as_link_lost(link, l_track, l_raceline):
    p, sim, plant = link
    silenced = []

    def silence_after_half_a_second(row):  # once the run drives (not during reset: that is another error)
        if not silenced and row["t"] >= 0.5:
            silenced.append((row["t"], time.monotonic()))
            threading.Thread(target=sim.stop).start()

    mpc = MPC(p, roll=False)
    res = run_laps(l_track, l_raceline, plant, p, roll=False, laps=1, clock="realtime", mpc=mpc,
                   on_sample=silence_after_half_a_second, max_time_s=30.0)
    assert silenced and res.status == "link_lost", (res.status, res.events)
    ev = [e for e in res.events if e["kind"] == "link_lost"]
    ended = time.monotonic()
    assert ev and "robot link lost" in ev[0]["detail"]
    # The run ended once the silence had lasted the time-out (a load only makes that later), and
    # long before max_time_s (the generous upper bound only catches a link loss never noticed).
    (t_silenced, wall_silenced), sim_time = silenced[0], res.summary["sim_time_s"]
    assert ended - wall_silenced >= STATE_TIMEOUT_S - 0.1
    assert t_silenced < sim_time < t_silenced + STATE_TIMEOUT_S + 10.0


@pytest.mark.realtime
def test_robot_sim_command_serves_and_reports(tmp_path):
    domain = next(_DOMAINS)
    exe = str(Path(sys.executable).with_name("rollrace"))
    out = subprocess.run([exe, "robot-sim", "--domain", str(domain), "--duration", "0.5"], capture_output=True,
                         text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "robot-sim: 250 steps" in out.stderr and re.search(r"kept \d+% of the wall clock", out.stderr), out.stderr
    assert "scheduling" in out.stderr
    bad = subprocess.run([exe, "robot-sim", "--track", str(tmp_path / "none.json")], capture_output=True, text=True,
                         timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and bad.stderr.startswith("error:")
    bad = subprocess.run([exe, "robot-sim", "--priority", "fifo"], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert bad.returncode == 2 and "unknown --priority 'fifo'" in bad.stderr
