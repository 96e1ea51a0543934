"""MuJoCo Go2-W plant driven through the model-based low level: standing, driving, cornering
with the real MPC, lean, measured load transfer, events, and Unitree's reference model."""

import math
from pathlib import Path

import numpy as np
import pytest

from controller.loop import run_laps
from controller.model import BETA, PSI, PSI_DOT, THETA, V, X, Y, theta_star
from controller.mpc.solver import MPC
from controller.params import Params, with_overrides
from controller.robot import go2w_model as gm
from controller.lowlevel.command import LowLevelCommand
from controller.plants.mujoco_go2w import MujocoGo2WPlant

P = Params()
G = 9.81
UNITREE = Path(__file__).resolve().parents[2] / "shared" / "models" / "unitree_go2w" / "scene_flat.xml"
NO_UNITREE = (f"missing {UNITREE}: the Unitree Go2-W reference model is the reference copy in ../shared "
              "(next to the repository, not shipped with it); a fresh clone without ../shared skips this")


def drive(plant, lowlevel, seconds, v=0.0, psi_dot=0.0, lean=0.0, ramp_s=0.0, v0=None):
    """Run the low level at 50 Hz and the plant at 500 Hz; returns per-50-Hz (state, telemetry).

    The commands ramp linearly over ramp_s, the speed from v0 (default: from rest)."""
    out = []
    n = int(round(seconds * P.rates.policy_hz))
    v0 = 0.0 if v0 is None else v0
    for i in range(n):
        k = min(1.0, (i + 1) / (ramp_s * P.rates.policy_hz)) if ramp_s > 0 else 1.0
        cmd = LowLevelCommand(v_target=v0 + (v - v0) * k, psi_dot_target=psi_dot * k, lean_target=lean * k)
        plant.step(lowlevel.update(cmd, plant), 1.0 / P.rates.policy_hz)
        out.append((plant.state, plant.telemetry()))
    return out


@pytest.fixture
def plant():
    return MujocoGo2WPlant(P)


def test_reset_places_the_robot_moving_as_z0_says(plant):
    z0 = np.array([1.0, -2.0, 0.7, 0.4, 0.0, 0.0, 1.5, 0.0])
    plant.reset(z0)
    z = plant.state
    assert np.allclose(z[[X, Y, PSI]], z0[[X, Y, PSI]], atol=1e-6)
    assert z[V] == pytest.approx(1.5, abs=1e-6) and z[PSI_DOT] == pytest.approx(0.4, abs=1e-6)
    assert abs(z[THETA]) < 1e-9 and abs(z[BETA]) < 1e-6
    q, qd = plant.joint_state()
    assert q.shape == (16,) and qd.shape == (16,)
    # wheels spin with the ground: (v - psi_dot y_i) / r
    expect = (1.5 - 0.4 * np.asarray(plant.geometry.wheel_y)) / plant.geometry.wheel_radius
    assert np.allclose(qd[12:], expect, rtol=1e-9)
    plant.step(plant.make_lowlevel(P).update(LowLevelCommand(v_target=1.5, psi_dot_target=0.4), plant), 0.002)
    assert np.all(plant.wheel_loads() > 0.0), "tires not on the floor after reset"


def test_step_substeps_at_the_physics_rate(plant):
    ll = plant.make_lowlevel(P)
    t0 = plant.t
    plant.step(ll.update(LowLevelCommand(), plant), 0.02)
    assert plant.t - t0 == pytest.approx(0.02)
    assert plant.data.time == pytest.approx(0.02)
    with pytest.raises(TypeError):
        plant.step(LowLevelCommand(), 0.002)


def test_stands_and_holds_the_stance_for_2_s(plant):
    ll = plant.make_lowlevel(P)
    h0 = plant.data.qpos[2]
    rows = drive(plant, ll, 2.0)
    z, tel = rows[-1]
    q, _ = plant.joint_state()
    assert np.allclose(q[:12], np.tile(P.go2w.stance, 4), atol=0.03)
    assert abs(plant.data.qpos[2] - h0) < 0.01
    assert abs(z[THETA]) < 0.01 and abs(tel.extra["pitch"]) < 0.01
    assert np.hypot(z[X], z[Y]) < 0.02
    loads = np.asarray(tel.wheel_loads)
    assert np.all(loads > 0.15 * plant.mass * G)
    assert loads.sum() == pytest.approx(plant.mass * G, rel=0.03)
    assert abs(tel.ltr) < 0.02
    assert not plant.rolled_over and plant.pop_events() == []


def test_drives_straight_at_1_m_s_with_all_wheels_loaded(plant):
    ll = plant.make_lowlevel(P)
    rows = drive(plant, ll, 4.0, v=1.0, ramp_s=1.0)
    v = np.array([z[V] for z, _ in rows[-50:]])
    assert np.mean(v) == pytest.approx(1.0, abs=0.05)
    loads = np.array([tel.wheel_loads for _, tel in rows[-50:]])
    assert np.all(loads > 0.15 * plant.mass * G)
    assert np.mean(loads.sum(axis=1)) == pytest.approx(plant.mass * G, rel=0.05)
    z = rows[-1][0]
    assert abs(z[Y]) < 0.05 and abs(z[PSI]) < 0.05  # straight
    assert not plant.rolled_over


def test_steady_left_turn_lean_and_measured_load_transfer(plant):
    """At 1.5 m/s and 1 rad/s (a_y ~ 1.5 m/s^2): roll OFF stays level and the measured LTR
    (contact forces) is positive like the formula's; roll ON leans into the turn (theta < 0, the
    sign of theta*) and the measured LTR drops."""
    v, r = 1.5, 1.0
    ts = float(theta_star(v, r, P.vehicle))
    res = {}
    for roll in (False, True):
        z0 = np.zeros(8)
        z0[V] = v
        plant.reset(z0)
        ll = plant.make_lowlevel(P)
        rows = drive(plant, ll, 3.5, v=v, psi_dot=r, lean=ts if roll else 0.0, ramp_s=0.5, v0=v)[-75:]
        assert not plant.rolled_over
        res[roll] = dict(
            theta=np.mean([z[THETA] for z, _ in rows]),
            yaw=np.mean([z[PSI_DOT] for z, _ in rows]),
            a_y=np.mean([tel.a_y for _, tel in rows]),
            ltr=np.mean([tel.ltr for _, tel in rows]),
            ltr_formula=np.mean([tel.extra["ltr_formula"] for _, tel in rows]),
        )
    off, on = res[False], res[True]
    for d in (off, on):
        assert d["yaw"] == pytest.approx(r, abs=0.1)  # the yaw loop delivers the yaw rate
        assert d["a_y"] == pytest.approx(v * r, rel=0.25)
    assert abs(off["theta"]) < 0.03
    assert off["ltr"] > 0.1 and off["ltr_formula"] > 0.1  # right (outer) wheels carry more
    assert on["theta"] < 0 and np.sign(on["theta"]) == np.sign(ts)
    assert on["theta"] == pytest.approx(ts, abs=0.05)
    assert on["ltr"] < 0.8 * off["ltr"]


def test_lift_off_event_names_the_wheel(plant):
    z0 = np.zeros(8)
    z0[V] = 1.0
    plant.reset(z0)
    ll = plant.make_lowlevel(P)
    drive(plant, ll, 0.3, v=1.0, v0=1.0)
    assert plant.pop_events() == []
    fl = plant.wheel_geoms[1]
    for g in fl:  # the FL tire stops colliding: it sinks through the floor
        plant.model.geom_contype[g] = 0
        plant.model.geom_conaffinity[g] = 0
    drive(plant, ll, 0.2, v=1.0, v0=1.0)
    events = plant.pop_events()
    lifts = [e for e in events if e.kind == "lift_off"]
    assert [e.detail for e in lifts] == ["FL wheel"]
    drive(plant, ll, 0.2, v=1.0, v0=1.0)
    assert not [e for e in plant.pop_events() if e.detail == "FL wheel"]  # once per episode
    plant.reset(z0)  # a new episode reports again
    drive(plant, ll, 0.1, v=1.0, v0=1.0)
    assert "FL wheel" in [e.detail for e in plant.pop_events() if e.kind == "lift_off"]


def test_rollover_when_the_trunk_tips(plant):
    ll = plant.make_lowlevel(P)
    drive(plant, ll, 0.1)
    b = gm.free_joint_qpos_id(plant.model)
    plant.data.qpos[b + 3:b + 7] = (math.cos(0.6), math.sin(0.6), 0.0, 0.0)  # roll 1.2 rad
    plant.data.qpos[b + 2] += 0.2
    drive(plant, ll, 0.02)
    assert plant.rolled_over
    assert [e.kind for e in plant.pop_events()].count("rollover") == 1


def test_psi_is_continuous_across_pi(plant):
    z0 = np.zeros(8)
    z0[PSI], z0[V], z0[PSI_DOT] = math.pi - 0.05, 1.0, 1.0
    plant.reset(z0)
    ll = plant.make_lowlevel(P)
    rows = drive(plant, ll, 0.5, v=1.0, psi_dot=1.0, v0=1.0)
    assert rows[-1][0][PSI] > math.pi


def test_loads_agree_with_go2w_model_and_are_estimated_from_the_leg_torques(plant):
    ll = plant.make_lowlevel(P)
    drive(plant, ll, 1.0)
    assert np.allclose(plant.wheel_loads(), gm.wheel_normal_forces(plant.model, plant.data, plant.wheel_geoms))
    drive(plant, ll, 0.1)
    est = ll.last["loads_est"]
    assert np.allclose(est, plant.wheel_loads(), atol=5.0)


@pytest.fixture(scope="module")
def corner_run(l_track, l_raceline):
    plant = MujocoGo2WPlant(P)
    res = run_laps(l_track, l_raceline, plant, P, roll=True, laps=1, mpc=MPC(P, roll=True), max_time_s=6.0)
    return res


def test_closed_loop_with_the_mpc_drives_the_first_corners(corner_run, l_track):
    res = corner_run
    s = res.samples
    assert res.status != "rollover", res.events
    first_corner_end = 2.251 + 3.62069  # straight + first left turn of the L-track [m]
    assert s["progress_m"][-1] > first_corner_end + 2.0
    assert np.max(np.abs(s["cte"])) < 0.6
    assert np.mean(np.abs(s["cte"])) < 0.25
    assert "load_fr" in s and np.all(np.isfinite(s["ltr"]))


def test_closed_loop_roll_on_leans_into_the_turns(corner_run):
    s = corner_run.samples
    turning = s["theta_star"] < -0.1  # left turns
    assert np.count_nonzero(turning) > 50
    assert np.mean(s["theta"][turning]) < -0.1
    assert np.mean(np.sign(s["theta"][turning]) == -1) > 0.9


def test_closed_loop_roll_off_at_v_max_3_holds_the_fast_corner(l_track, l_raceline):
    """Roll OFF at the paper's v_max once rolled over 7.6 s in (the outer rear thigh saturated
    by its tire's drive force and the leg folded): the low level (traction limit, damped legs,
    smooth targets) keeps every leg motor below its limit and all four wheels down through the
    whole first lap."""
    plant = MujocoGo2WPlant(P)
    thigh = []
    res = run_laps(l_track, l_raceline, plant, P, roll=False, laps=1, mpc=MPC(P, roll=False), max_time_s=12.0,
                   on_sample=lambda row: thigh.append(np.abs(plant._tau[1:12:3])))
    assert res.status == "completed", res.events
    assert res.summary["lift_offs"] == 0 and res.summary["sim_time_s"] > 7.6
    assert np.max(thigh) < 0.99 * plant.tau_max[1]


@pytest.mark.skipif(not UNITREE.is_file(), reason=NO_UNITREE)
def test_unitree_reference_model_loads_and_stands():
    plant = MujocoGo2WPlant(P, model_path=str(UNITREE))
    assert plant.model.nu == 16 and plant.model.nq == 23
    assert plant.mass == pytest.approx(19.13, abs=0.05)
    geom = plant.geometry
    assert geom.wheel_radius == pytest.approx(0.086, abs=0.002)
    assert geom.feet_width > 0.3
    ll = plant.make_lowlevel(P)
    rows = drive(plant, ll, 2.0)
    z, tel = rows[-1]
    assert abs(z[THETA]) < 0.02 and abs(tel.extra["pitch"]) < 0.02
    assert np.all(np.asarray(tel.wheel_loads) > 0.1 * plant.mass * G)
    assert sum(tel.wheel_loads) == pytest.approx(plant.mass * G, rel=0.05)
    assert tel.extra["base_height"] == pytest.approx(0.42, abs=0.03)
    assert not plant.rolled_over


def test_wheel_torque_limit_cuts_motoring_torque_only():
    from controller.robot.legs import wheel_torque_limit

    tau_max = np.full(4, 15.0)
    # beyond the cap: no torque that would spin the wheel faster; braking torque passes
    np.testing.assert_allclose(wheel_torque_limit([5, 5, -5, -5], [10, 31, 31, -31], tau_max, 30.1), [5, 0, -5, 0])
    # a knee at 20 rad/s: full torque below it, linear to 0 at the cap
    got = wheel_torque_limit([15, 15, 15], [10, 20, 25.05], tau_max[:3], 30.1, 20.0)
    np.testing.assert_allclose(got, [15, 15, 15 * (30.1 - 25.05) / 10.1])
    np.testing.assert_allclose(wheel_torque_limit([9, -9], [50, -50], tau_max[:2], 0.0), [9, -9])  # no cap


def test_the_wheel_speed_cap_holds_the_robots_speed(l_track, l_raceline):
    from controller.loop import run_laps

    cap = 15.0  # rad/s: ~1.3 m/s at the wheel radius, well below the raceline's speeds
    params = with_overrides(P, {"mujoco": {"wheel_speed_max": cap}, "laps": {"start": "standing"}})
    plant = MujocoGo2WPlant(params)
    res = run_laps(l_track, l_raceline, plant, params, roll=False, laps=1)
    assert res.status == "completed", (res.status, res.events[:3])
    v_cap = cap * plant.geometry.wheel_radius
    assert np.max(res.samples["v"]) < 1.15 * v_cap  # skid-steer: the outer wheels turn faster than the body
    assert res.laps[0].time_s > l_track.length_m / (1.15 * v_cap)
