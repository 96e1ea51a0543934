"""Robot link safety (`--plant go2w`): a frozen stream is a lost link, every command inside the
robot's limits, a stop honoured while the plant connects and stands the robot up, and the
run-level safety ranges of the link's and the PD's parameters.

DDS over loopback against the MuJoCo robot-sim, as tests/test_go2w_dds.py (its fixtures and
link time-outs sized for a loaded machine). Timing bounds here only catch a hang; the link's
figures are `rollrace bench dds`.
"""

import re
import threading
import time

import numpy as np
import pytest
from dds_domains import domains

from controller.link.plant import Go2WDDSPlant, LinkStopped, gain_limits
from controller.link.sim import Go2WSimServer, targets_from_lowcmd
from controller.loop import run_laps
from controller.mpc.solver import MPC
from controller.params import Params, ParamsError, with_overrides
from controller.params.sim import GO2W_WHEEL_SPEED_MAX_RAD_S
from controller.plants.base import PlantError
from controller.robot.legs import JointTargets, lean_leg_angles
from controller.run_inputs import GO2W_FACTS, SAFETY_RANGES, check_run_params

_DOMAINS = domains("link_safety")
# Link time-outs for a loaded machine, as test_go2w_dds (not runs: outside the safety ranges).
STATE_TIMEOUT_S = 2.0
CONNECT_TIMEOUT_S = 20.0


def params_on(domain: int, **dds) -> Params:
    dds = {"state_timeout_s": STATE_TIMEOUT_S, "connect_timeout_s": CONNECT_TIMEOUT_S, **dds}
    return with_overrides(Params(), {"dds": {"domain": domain, "interface": "lo", **dds}})


def _wait(cond, seconds: float = 30.0, what: str = "") -> None:
    end = time.monotonic() + seconds
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.005)


@pytest.fixture()
def link():
    domain = next(_DOMAINS)
    p = params_on(domain, stand_s=0.3)
    sim = Go2WSimServer(p, domain=domain, interface="lo", start=(0.0, 0.0, 0.0)).start()
    plant = Go2WDDSPlant(p)
    yield p, sim, plant
    sim.stop()


def _hold(plant, p) -> JointTargets:
    ll = plant.make_lowlevel(p)
    return JointTargets(q_des=lean_leg_angles(0.0, plant.geometry, p.model_based.knee_margin),
                        qd_des=np.zeros(16), kp=ll.kp, kd=ll.kd)


# --------------------------------------------------------------------------- frozen content


@pytest.mark.realtime
def test_a_frozen_lowstate_tick_ends_the_run_as_link_lost_with_damping(link, l_track, l_raceline):
    p, sim, plant = link
    frozen = []

    def freeze_after_half_a_second(row):  # once the run drives: the samples keep coming, the tick stops
        if not frozen and row["t"] >= 0.5:
            frozen.append((time.monotonic(), sim.stats["damping"]))
            sim.freeze_tick()

    res = run_laps(l_track, l_raceline, plant, p, roll=False, laps=1, clock="realtime", mpc=MPC(p, roll=False),
                   on_sample=freeze_after_half_a_second, max_time_s=30.0)
    ended = time.monotonic()
    assert frozen and res.status == "link_lost", (res.status, res.events)
    ev = [e for e in res.events if e["kind"] == "link_lost"]
    assert ev and re.search(r"robot link lost: LowState tick frozen at \d+ for [\d.]+ s while samples still arrive",
                            ev[0]["detail"]), ev
    (wall_frozen, damping_before) = frozen[0]
    assert ended - wall_frozen >= STATE_TIMEOUT_S - 0.1  # the content, not the silence, timed out
    assert plant.stats["states"] > 0 and sim.stats["steps"] > 0
    # the robot got the soft stop after the loss: damping-only commands, Kd dds.damping_kd
    _wait(lambda: sim.stats["damping"] - damping_before >= 10, what="the sim taking damping commands")
    cmd = targets_from_lowcmd(sim.last_cmd)
    assert not cmd.kp.any() and np.allclose(cmd.kd, p.dds.damping_kd)


@pytest.mark.realtime
def test_a_frozen_mocap_stamp_is_a_lost_link(link):
    p, sim, plant = link
    plant.reset()
    hold = _hold(plant, p)
    sim.freeze_mocap_stamp()
    t0 = time.monotonic()
    with pytest.raises(PlantError, match=r"robot link lost: mocap stamp frozen at [\d.]+ for"):
        while time.monotonic() - t0 < STATE_TIMEOUT_S + 30.0:  # the bound only catches a loss never noticed
            plant.step(hold, p.plant.dt)
            time.sleep(p.plant.dt)
    assert time.monotonic() - t0 >= STATE_TIMEOUT_S - 0.1


# --------------------------------------------------------------------------- clamps


def test_every_command_is_clamped_to_the_robots_limits():
    p = params_on(next(_DOMAINS))  # no robot needed: the command is built, not sent
    plant = Go2WDDSPlant(p)
    lo, hi = np.asarray(plant.geometry.leg_lower), np.asarray(plant.geometry.leg_upper)
    q = np.where(np.arange(12) % 2 == 0, hi + 1.0, lo - 1.0)
    qd = np.r_[np.zeros(12), 100.0, -100.0, 5.0, -5.0]
    kp, kd = np.full(16, 1000.0), np.full(16, 100.0)
    t = targets_from_lowcmd(plant.safe_command(q, qd, kp, kd, tau_ff=np.full(16, 1e3)))
    assert np.allclose(t.q_des, np.where(np.arange(12) % 2 == 0, hi, lo), atol=1e-6)
    wmax = p.go2w.wheel_speed_max_rad_s
    assert wmax == GO2W_WHEEL_SPEED_MAX_RAD_S == p.fourwheel.wheel_speed_max == 30.1  # one source
    assert np.allclose(t.qd_des[12:], [wmax, -wmax, 5.0, -5.0], atol=1e-5)
    kp_max, kd_max = gain_limits()
    assert np.allclose(t.kp, kp_max) and not t.kp[12:].any()  # wheels: speed control, Kp 0
    assert np.allclose(t.kd[:12:3], SAFETY_RANGES["model_based.kd_hip"][1])
    assert np.allclose(t.kd[12:], SAFETY_RANGES["model_based.kd_wheel"][1])
    assert plant.stats["clamped"] == 1
    # targets inside the limits go through unchanged and are not counted
    ll = plant.make_lowlevel(p)
    stance = lean_leg_angles(0.0, plant.geometry, p.model_based.knee_margin)
    t = targets_from_lowcmd(plant.safe_command(stance, np.r_[np.zeros(12), 10.0, 10, 10, 10], ll.kp, ll.kd))
    assert np.allclose(t.q_des, stance, atol=1e-6) and np.allclose(t.kp, ll.kp) and plant.stats["clamped"] == 1
    # a non-finite target is the damping command, and an event
    t = targets_from_lowcmd(plant.safe_command(np.full(12, np.nan), np.zeros(16), ll.kp, ll.kd))
    assert not t.kp.any() and np.allclose(t.kd, p.dds.damping_kd)
    assert [e.kind for e in plant.pop_events()] == ["unsafe_target"]


@pytest.mark.realtime
def test_an_out_of_range_target_arrives_clamped_at_the_robot(link):
    p, sim, plant = link
    plant.reset()
    hold = _hold(plant, p)
    lo = np.asarray(plant.geometry.leg_lower)
    q = hold.q_des.copy()
    q[2::3] = lo[2::3] - 0.5  # calves past their limit
    qd = np.r_[np.zeros(12), np.full(4, 80.0)]  # wheels far past the motor's 30.1 rad/s
    kp, kd = hold.kp.copy(), hold.kd.copy()
    kp[12:] = 50.0  # a wheel position gain (the wheels are speed-controlled)
    wild = JointTargets(q_des=q, qd_des=qd, kp=kp, kd=kd)
    seen = []

    def arrived():
        plant.step(wild, p.plant.dt)
        if sim.last_cmd is not None:
            t = targets_from_lowcmd(sim.last_cmd)
            if t.qd_des[12:].any():
                seen.append(t)
        return bool(seen)

    _wait(arrived, what="the sim taking the wild command")
    plant.end_run()
    t = seen[0]
    assert np.allclose(t.q_des[2::3], lo[2::3], atol=1e-6)
    assert np.allclose(t.qd_des[12:], p.go2w.wheel_speed_max_rad_s, atol=1e-5)
    assert not t.kp[12:].any() and plant.stats["clamped"] >= 1


# --------------------------------------------------------------------------- stop during reset


def test_a_stop_while_connecting_aborts_promptly_with_a_clear_error():
    p = params_on(next(_DOMAINS))  # nobody on this domain; connect_timeout_s is 20 s
    plant = Go2WDDSPlant(p)
    stop = threading.Event()
    plant.bind_stop(stop)
    threading.Timer(0.3, stop.set).start()
    t0 = time.monotonic()
    with pytest.raises(LinkStopped, match=r"stop requested during connect .*the robot got the damping command"):
        plant.reset()
    assert time.monotonic() - t0 < p.dds.connect_timeout_s  # long before the connect time-out
    assert plant.stats["damping"] >= round(p.dds.damping_s / p.plant.dt)  # damping held for damping_s


@pytest.mark.realtime
def test_a_stop_during_stand_up_damps_and_aborts(link):
    _, sim, _ = link
    p = with_overrides(sim.params, {"dds": {"stand_s": 20.0}})  # a long stand-up to stop inside
    plant = Go2WDDSPlant(p)
    n_stand = round(p.dds.stand_s / p.plant.dt)

    def stop_once_standing_up():
        _wait(lambda: plant.stats["commands"] > 20, what="the stand-up")
        plant.request_stop()

    threading.Thread(target=stop_once_standing_up, daemon=True).start()
    with pytest.raises(LinkStopped, match="stop requested during stand-up"):
        plant.reset()
    assert plant.stats["commands"] - plant.stats["damping"] < n_stand  # the stand-up was cut short
    assert plant.stats["damping"] >= round(p.dds.damping_s / p.plant.dt)
    _wait(lambda: sim.stats["damping"] > 0, what="the sim taking damping commands")


@pytest.mark.realtime
def test_a_stop_during_the_run_sends_damping_at_once(link):
    p, sim, plant = link
    stop = threading.Event()
    plant.bind_stop(stop)
    plant.reset()
    hold = _hold(plant, p)
    plant.step(hold, p.plant.dt)
    stop.set()
    before = sim.stats["damping"]
    _wait(lambda: plant.step(hold, p.plant.dt) or sim.stats["damping"] > before, what="damping after the stop")


# --------------------------------------------------------------------------- safety ranges of a run


def test_the_defaults_are_inside_every_safety_range():
    check_run_params(Params())
    for name, (lo, hi, _, why) in SAFETY_RANGES.items():
        assert lo < hi and why and "\n" not in why, name


@pytest.mark.parametrize("name", sorted(SAFETY_RANGES))
def test_each_safety_range_is_enforced_with_its_dotted_name(name):
    lo, hi, unit, _ = SAFETY_RANGES[name]
    section, key = name.split(".")
    for bad in (hi * 2 + 1, lo - 1 if lo == int(lo) else lo / 2):
        value = int(bad) if isinstance(lo, int) else float(bad)
        try:
            p = with_overrides(Params(), {section: {key: value}})
        except ParamsError:  # the dataclass's own rule refuses it first (a domain below 0, ...)
            continue
        with pytest.raises(ParamsError, match=re.escape(f"{name} ({value!r}) must be between {lo} and {hi}")):
            check_run_params(p)
    check_run_params(with_overrides(Params(), {section: {key: hi}}))
    check_run_params(with_overrides(Params(), {section: {key: lo}}))


def test_a_run_may_narrow_the_robots_joint_ranges_and_torques_but_not_widen_them():
    assert "calf_range" in GO2W_FACTS and "wheel_torque_nm" in GO2W_FACTS
    check_run_params(with_overrides(Params(), {"go2w": {"calf_range": [-2.5, -0.9], "wheel_torque_nm": 10.0}}))
    with pytest.raises(ParamsError, match=re.escape("go2w.calf_range (-3.0, -0.9) must lie within the robot's")):
        check_run_params(with_overrides(Params(), {"go2w": {"calf_range": [-3.0, -0.9]}}))
    with pytest.raises(ParamsError, match=re.escape("go2w.hip_torque_nm (30.0) must be at most the robot's 23.7")):
        check_run_params(with_overrides(Params(), {"go2w": {"hip_torque_nm": 30.0}}))
