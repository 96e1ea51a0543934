"""Four-wheel plant: loads, eq. (ltr) from the wheel loads, friction limits, skid-steer yaw cap,
lift-off and rollover, conventions. Every expectation is computed here from the parameters
and the physics, not read back from the code under test."""

import math

import numpy as np
import pytest

from controller.lowlevel.direct import DirectLowLevel
from controller.model import BETA, PSI, PSI_DOT, THETA, V, X, Y
from controller.params import Params, with_overrides
from controller.plants.base import LowLevelCommand
from controller.plants.bicycle import BicyclePlant
from controller.plants.fourwheel import FourWheelPlant

P = Params()
VP = P.vehicle
DT = P.plant.dt
MG = VP.m * VP.g
L = VP.l_f + VP.l_r


def _z(v=2.0, psi_dot=0.0, theta=0.0, beta=0.0):
    return np.array([0.0, 0.0, 0.0, psi_dot, theta, 0.0, v, beta])


def _drive(plant, seconds, m_psi=0.0, a_x=0.0, lean=0.0, hold_v=None, each=None):
    """Step `seconds`; lean may be 'star' (theta* from the measured state); hold_v: P speed loop."""
    for _ in range(int(round(seconds / DT))):
        z = plant.state
        lean_target = -math.atan(z[V] * z[PSI_DOT] / VP.g) if lean == "star" else lean
        ax = 3.0 * (hold_v - z[V]) if hold_v is not None else a_x
        plant.step(LowLevelCommand(a_x=ax, m_psi=m_psi, lean_target=lean_target), DT)
        if each is not None:
            each(plant)
        if plant.rolled_over:
            break
    return plant


def _eq_ltr(a_y, theta):
    return 2.0 * VP.h / VP.w * (a_y / VP.g * math.cos(theta) + math.sin(theta))


def test_interface():
    plant = FourWheelPlant(P)
    assert plant.name == "fourwheel"
    assert isinstance(plant.make_lowlevel(P), DirectLowLevel)
    plant.reset(_z(1.0))
    assert plant.t == 0.0 and plant.state.shape == (8,) and not plant.rolled_over
    assert plant.pop_events() == []


def test_static_loads_sum_to_weight_and_split_by_axle_position():
    plant = FourWheelPlant(P)
    plant.reset(_z(1.0))
    _drive(plant, 0.5)
    n_fr, n_fl, n_rr, n_rl = plant.telemetry().wheel_loads
    assert n_fr + n_fl + n_rr + n_rl == pytest.approx(MG, rel=1e-9)
    assert n_fr == pytest.approx(n_fl) and n_rr == pytest.approx(n_rl)
    assert n_fr + n_fl == pytest.approx(MG * VP.l_r / L, rel=1e-6)
    assert n_rr + n_rl == pytest.approx(MG * VP.l_f / L, rel=1e-6)
    assert plant.telemetry().ltr == pytest.approx(0.0, abs=1e-9)


def test_acceleration_moves_load_to_the_rear_axle():
    plant = FourWheelPlant(P)
    plant.reset(_z(1.0))
    _drive(plant, 0.5, a_x=1.0)
    a_x = P.delivery.a_x * 1.0  # delivered
    n_fr, n_fl, n_rr, n_rl = plant.telemetry().wheel_loads
    assert n_fr + n_fl + n_rr + n_rl == pytest.approx(MG, rel=1e-9)
    assert n_rr + n_rl == pytest.approx(MG * VP.l_f / L + VP.m * a_x * VP.h / L, rel=1e-6)
    assert plant.state[V] == pytest.approx(1.0 + 0.5 * a_x, rel=1e-3)


def test_steady_turn_ltr_from_wheel_loads_matches_eq_ltr():
    plant = FourWheelPlant(P)
    plant.reset(_z(2.5))
    _drive(plant, 3.0, m_psi=15.0)  # a_x = 0: constant M_psi until steady
    tel, z = plant.telemetry(), plant.state
    n_fr, n_fl, n_rr, n_rl = tel.wheel_loads
    ltr_loads = ((n_fr + n_rr) - (n_fl + n_rl)) / (n_fr + n_fl + n_rr + n_rl)
    assert z[PSI_DOT] > 0.2 and tel.a_y > 0.5  # a real left turn
    assert ltr_loads == pytest.approx(tel.ltr, abs=1e-12)
    assert ltr_loads == pytest.approx(_eq_ltr(tel.a_y, z[THETA]), rel=2e-3)
    assert ltr_loads > 0.0  # the right (outer) wheels carry more
    # per axle too
    assert (n_fr - n_fl) / (n_fr + n_fl) == pytest.approx(ltr_loads, rel=1e-9)
    assert (n_rr - n_rl) / (n_rr + n_rl) == pytest.approx(ltr_loads, rel=1e-9)
    # a_y is the CG's: v (beta_dot + psi_dot) = v psi_dot in a steady turn
    assert tel.a_y == pytest.approx(z[V] * z[PSI_DOT], rel=1e-2)


def test_level_stance_rolls_outward_and_leaning_to_theta_star_removes_most_ltr():
    level = FourWheelPlant(P)
    level.reset(_z(2.5))
    _drive(level, 3.0, m_psi=15.0)
    lean = FourWheelPlant(P)
    lean.reset(_z(2.5))
    _drive(lean, 3.0, m_psi=15.0, lean="star")
    zl, zs = level.state, lean.state
    assert zl[THETA] > 0.0  # legs are stiff, not rigid: the body rolls a little outward
    # static suspension deflection m a_y h / (I_x wn^2) is a few hundredths of a rad
    a_y = level.telemetry().a_y
    assert zl[THETA] == pytest.approx(VP.m * a_y * VP.h / (VP.i_x * P.fourwheel.roll_wn**2), rel=0.1)
    assert zs[THETA] < -0.05  # leaning into the left turn
    assert abs(lean.telemetry().ltr) < 0.1 * abs(level.telemetry().ltr)
    assert lean.telemetry().a_y == pytest.approx(a_y, rel=0.05)  # at matched lateral acceleration


def test_combined_force_of_each_wheel_stays_within_mu_n():
    fw = P.fourwheel
    n0 = MG / 4.0
    worst, saturated = [0.0], [0]

    def check(plant):
        tel = plant.telemetry()
        for fx, fy, n in zip(tel.extra["fx"], tel.extra["fy"], tel.wheel_loads):
            mu_i = max(0.0, fw.mu * (1.0 - fw.load_sensitivity * (n - n0) / n0))
            f = math.hypot(fx, fy)
            assert f <= mu_i * n * (1.0 + 1e-9) + 1e-9
            if f >= 0.99 * mu_i * n:
                saturated[0] += 1
            worst[0] = max(worst[0], f / (mu_i * n) if n > 0 else 0.0)

    plant = FourWheelPlant(P)
    plant.reset(_z(2.5))
    for k in range(6):  # hard slalom with braking and acceleration
        _drive(plant, 0.5, m_psi=(80.0 if k % 2 == 0 else -80.0), a_x=(2.0 if k % 3 else -2.0), each=check)
    assert saturated[0] > 100  # the limit was reached, so the check meant something
    assert worst[0] <= 1.0 + 1e-9


def test_linear_range_reproduces_the_bicycle_axle_stiffnesses():
    # Small slips: per-wheel stiffness proportional to load adds up to the paper's C_af, C_ar.
    four = FourWheelPlant(P)
    four.reset(_z(2.0))
    _drive(four, 2.0, m_psi=1.0)
    bike = BicyclePlant(P, roll_model="suspension")
    bike.reset(_z(2.0))
    for _ in range(int(2.0 / DT)):
        bike.step(LowLevelCommand(m_psi=1.0), DT)
    assert four.state[PSI_DOT] == pytest.approx(bike.state[PSI_DOT], rel=0.03)
    assert four.state[BETA] == pytest.approx(bike.state[BETA], rel=0.05, abs=2e-4)


def test_unloaded_inner_wheels_cap_the_yaw_moment_and_leaning_raises_it():
    # Near the grip limit (2 m/s, far more M_psi than the wheels can deliver) the inner
    # wheels' friction caps the skid-steer yaw moment. Leaning in (theta*) keeps them loaded,
    # leaning out unloads them further.
    rates, a_ys, m_z = {}, {}, {}
    for name, lean in (("out", 0.3), ("level", 0.0), ("star", "star")):
        plant = FourWheelPlant(P)
        plant.reset(_z(2.0))
        _drive(plant, 3.0, m_psi=40.0, lean=lean, hold_v=2.0)
        assert not plant.rolled_over
        rates[name], a_ys[name] = plant.state[PSI_DOT], plant.telemetry().a_y
        m_z[name] = plant.telemetry().extra["m_z_wheels"]
    delivered = P.delivery.m_psi * 40.0
    assert m_z["level"] < 0.6 * delivered  # saturated: the wheels deliver far less than asked
    assert m_z["star"] > m_z["level"] > 1.2 * m_z["out"]
    assert rates["star"] > 1.1 * rates["level"] > 1.5 * rates["out"]
    assert a_ys["star"] > 1.1 * a_ys["level"] > 1.5 * a_ys["out"]


def test_lift_off_is_reported_once_and_a_held_tip_rolls_over():
    # A hard high-speed left turn (3 m/s at 1.8 rad/s) with the legs leaning the body outward.
    plant = FourWheelPlant(P)
    plant.reset(_z(3.0, psi_dot=1.8, theta=0.37, beta=-0.05))
    events, ltrs = [], []

    def log(p):
        events.extend(p.pop_events())
        ltrs.append(p.telemetry().ltr)

    _drive(plant, 3.0, m_psi=30.0, lean=0.37, each=log)
    kinds = [e.kind for e in events]
    lifts = [e.detail.split()[0] for e in events if e.kind == "lift_off"]
    assert sorted(lifts) == ["FL", "RL"]  # the inner (left) wheels, once each
    assert max(ltrs) == pytest.approx(1.0)  # clipped: a lifted wheel carries nothing
    assert plant.rolled_over and kinds.count("rollover") == 1
    assert kinds.index("rollover") > kinds.index("lift_off")
    assert plant.state[THETA] > 0.37  # tipping towards the outside


def test_a_short_lift_off_lands_again():
    plant = FourWheelPlant(P)
    plant.reset(_z(3.0, psi_dot=1.5, theta=0.37, beta=-0.05))
    events = []
    _drive(plant, 3.0, lean=0.37, each=lambda p: events.extend(p.pop_events()))
    assert any(e.kind == "lift_off" for e in events)
    assert not plant.rolled_over
    assert plant.telemetry().extra["tip_angle"] == 0.0
    assert all(n > 0.0 for n in plant.telemetry().wheel_loads)


def test_lean_target_is_limited_by_the_leg_stroke_and_m_theta_is_not_applied():
    plant = FourWheelPlant(P)
    plant.reset(_z(1.0))
    _drive(plant, 2.0, lean=-1.0)
    lim = P.fourwheel.lean_max
    assert -lim - 0.1 < plant.state[THETA] < -lim + 1e-6  # at the stroke limit (plus gravity sag)
    assert not plant.rolled_over
    plant.reset(_z(1.0))
    for _ in range(500):
        plant.step(LowLevelCommand(m_theta=15.0), DT)
    assert plant.state[THETA] == pytest.approx(0.0, abs=1e-9)


def test_state_conventions():
    plant = FourWheelPlant(P)
    z0 = np.array([1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 1.5, 0.1])
    plant.reset(z0)
    assert np.allclose(plant.state, z0)  # v = forward speed, beta = atan2(v_lat, v_long)
    before = plant.state
    plant.step(LowLevelCommand(), 1e-5)
    after = plant.state
    heading = math.atan2(after[Y] - before[Y], after[X] - before[X])
    assert heading == pytest.approx(z0[PSI] + z0[BETA], abs=1e-4)  # velocity along psi + beta
    speed = math.hypot(after[Y] - before[Y], after[X] - before[X]) / 1e-5
    assert speed == pytest.approx(1.5 / math.cos(0.1), rel=1e-4)
    # left turn: psi_dot > 0, a_y > 0, and theta* < 0 is leaning left (into the turn)
    plant.reset(_z(2.0))
    _drive(plant, 2.0, m_psi=10.0, lean="star")
    z, tel = plant.state, plant.telemetry()
    assert z[PSI_DOT] > 0 and tel.a_y > 0 and z[THETA] < 0
    assert z[PSI] > 0 and z[Y] > 0


def test_step_is_deterministic():
    runs = []
    for _ in range(2):
        plant = FourWheelPlant(P, seed=1)
        plant.reset(_z(2.0))
        out = []
        for k in range(1500):
            plant.step(LowLevelCommand(a_x=math.sin(k * 0.01), m_psi=60.0 * math.sin(k * 0.004),
                                       lean_target=0.2 * math.cos(k * 0.003)), DT)
            out.append((*plant.state, plant.telemetry().ltr))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])


def test_low_speed_is_stable_under_the_slip_guard():
    # Below v_guard the slip denominators are frozen and the tires are stiffest (~1000/s,
    # beyond explicit Euler at 2 ms): a slow sideways slide must die out without ringing.
    plant = FourWheelPlant(P)
    plant.reset(_z(0.08, psi_dot=0.3, beta=0.3))
    v_y, r = [], []
    for _ in range(200):
        plant.step(LowLevelCommand(), DT)
        z = plant.state
        v_y.append(z[V] * math.tan(z[BETA]))
        r.append(z[PSI_DOT])
    for x in (np.array(v_y), np.array(r)):
        assert np.count_nonzero(np.diff(np.sign(x))) <= 5
        assert abs(x[-1]) < 1e-3 * abs(x[0])
    plant.reset(_z(0.05, psi_dot=0.5, beta=0.5))
    _drive(plant, 2.0, m_psi=20.0)
    z = plant.state
    assert np.all(np.isfinite(z)) and abs(z[V]) < 0.5 and abs(z[PSI_DOT]) < 10.0


def test_higher_friction_allows_more_lateral_acceleration():
    a_y = []
    for mu in (0.5, 1.0):
        p = with_overrides(P, {"fourwheel": {"mu": mu}})
        plant = FourWheelPlant(p)
        plant.reset(_z(3.0))
        _drive(plant, 4.0, m_psi=40.0, hold_v=3.0)
        a_y.append(plant.telemetry().a_y)
    assert a_y[1] > 1.3 * a_y[0]
