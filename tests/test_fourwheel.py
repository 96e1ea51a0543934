"""Four-wheel plant: combined-slip tires, velocity-controlled skid steer, loads and eq. (ltr),
what leaning does near the grip limit, lift-off and rollover, integration, conventions. Every
expectation is computed here from the parameters and the physics, not read back from the
code under test."""

import math
import random

import numpy as np
import pytest

from controller.lowlevel.direct import DirectLowLevel
from controller.model import BETA, PSI, PSI_DOT, THETA, V, X, Y
from controller.params import Params, with_overrides
from controller.lowlevel.command import LowLevelCommand
from controller.plants.bicycle import BicyclePlant
from controller.plants.fourwheel import FourWheelPlant
from controller.plants.tires import combined_slip, fiala

P = Params()
VP = P.vehicle
FW = P.fourwheel
DT = P.plant.dt
MG = VP.m * VP.g
L = VP.l_f + VP.l_r
N0 = MG / 4.0
U_MAX = FW.wheel_speed_max * P.go2w.wheel_radius_m  # top wheel surface speed [m/s]


def _z(v=2.0, psi_dot=0.0, theta=0.0, beta=0.0):
    return np.array([0.0, 0.0, 0.0, psi_dot, theta, 0.0, v, beta])


def _drive(plant, seconds, v=None, psi_dot=0.0, lean=0.0, each=None, **extra):
    """Step `seconds` under constant targets (v: the start speed if None); lean may be 'star'."""
    v_target = plant.state[V] if v is None else v
    for _ in range(int(round(seconds / DT))):
        z = plant.state
        lean_target = -math.atan(z[V] * z[PSI_DOT] / VP.g) if lean == "star" else lean
        plant.step(LowLevelCommand(v_target=v_target, psi_dot_target=psi_dot, lean_target=lean_target, **extra), DT)
        if each is not None:
            each(plant)
        if plant.rolled_over:
            break
    return plant


def _eq_ltr(a_y, theta):
    return 2.0 * VP.h / VP.w * (a_y / VP.g * math.cos(theta) + math.sin(theta))


def _mu(n):
    return max(0.0, FW.mu * (1.0 - FW.load_sensitivity * (n - N0) / N0))


def _ltr_from_loads(loads):
    n_fr, n_fl, n_rr, n_rl = loads
    return ((n_fr + n_rr) - (n_fl + n_rl)) / (n_fr + n_fl + n_rr + n_rl)


# -- tire --------------------------------------------------------------------------------


def test_combined_slip_stays_within_the_friction_limit_and_is_linear_at_small_slip():
    rng = random.Random(3)
    c, f_max = 400.0, 30.0
    for _ in range(2000):
        kappa, tan_a = rng.uniform(-3, 3), rng.uniform(-1.5, 1.5)
        fx, fy, *_ = combined_slip(kappa, tan_a, c, f_max)
        assert math.hypot(fx, fy) <= f_max * (1.0 + 1e-12)
        # the force opposes the slip vector (kappa, tan alpha): F_x along kappa, F_y against tan alpha
        assert fx * kappa >= 0.0 and fy * tan_a <= 0.0
        assert abs(fx * tan_a + fy * kappa) <= 1e-9 * (1.0 + abs(fx) + abs(fy))  # parallel to the slip
    fx, fy, *_ = combined_slip(1e-5, -2e-5, c, f_max)
    assert fx == pytest.approx(c * 1e-5, rel=1e-3) and fy == pytest.approx(c * 2e-5, rel=1e-3)
    # the magnitude is the brush curve of sigma: saturated beyond 3 F_max / C
    assert math.hypot(*combined_slip(0.3, 0.4, c, f_max)[:2]) == pytest.approx(f_max)
    assert fiala(3.0 * f_max / c, c, f_max)[0] == pytest.approx(f_max)


def test_a_spinning_wheel_loses_its_lateral_force():
    c, f_max, tan_a = 400.0, 30.0, 0.05  # a small slip angle: lateral force well below the limit
    fy_free = combined_slip(0.0, tan_a, c, f_max)[1]
    assert abs(fy_free) == pytest.approx(c * tan_a * (1 - c * tan_a / (3 * f_max) + (c * tan_a / (3 * f_max))**2 / 3))
    fys = [abs(combined_slip(k, tan_a, c, f_max)[1]) for k in (0.0, 0.1, 0.3, 1.0, 3.0)]
    assert all(a > b for a, b in zip(fys, fys[1:]))  # more wheel spin, less lateral force
    assert fys[-1] < 0.1 * fys[0]  # spinning at kappa = 3: the force is almost all longitudinal
    assert fys[-2] <= f_max * tan_a / math.hypot(1.0, tan_a) + 1e-9  # sliding: the slip direction's share


def test_combined_slip_jacobian_matches_finite_differences():
    c, f_max, h = 400.0, 30.0, 1e-7
    for kappa, tan_a in ((0.01, -0.02), (0.1, 0.05), (-0.4, 0.3), (2.0, -0.1), (0.0, 0.15)):
        _, _, dxk, dxt, dyk, dyt = combined_slip(kappa, tan_a, c, f_max)
        fx_k, fy_k = (np.array(combined_slip(kappa + h, tan_a, c, f_max)[:2])
                      - np.array(combined_slip(kappa - h, tan_a, c, f_max)[:2])) / (2 * h)
        fx_t, fy_t = (np.array(combined_slip(kappa, tan_a + h, c, f_max)[:2])
                      - np.array(combined_slip(kappa, tan_a - h, c, f_max)[:2])) / (2 * h)
        assert np.allclose([dxk, dxt, dyk, dyt], [fx_k, fx_t, fy_k, fy_t], rtol=1e-5, atol=1e-4)


# -- plant -------------------------------------------------------------------------------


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
    assert plant.state[V] == pytest.approx(1.0, abs=1e-6)  # the wheels hold the speed


def test_speed_follows_the_target_at_the_delivered_acceleration_bound_and_loads_the_rear():
    plant = FourWheelPlant(P)
    plant.reset(_z(1.0))
    b = P.mpc.bounds
    a_slew = P.delivery.a_x * max(b.a_x_max, -b.a_x_min)  # wheel speeds slew no faster
    accel = []
    _drive(plant, 0.4, v=2.0, each=lambda p: accel.append(p.telemetry().extra["a_x"]))
    tel = plant.telemetry()
    assert plant.state[V] == pytest.approx(1.0 + a_slew * 0.4, abs=0.06)  # tire lag ~ m v / C
    assert max(accel) < a_slew * 1.05 and tel.extra["a_x"] == pytest.approx(a_slew, rel=0.05)
    n_fr, n_fl, n_rr, n_rl = tel.wheel_loads
    assert n_fr + n_fl + n_rr + n_rl == pytest.approx(MG, rel=1e-9)
    assert n_rr + n_rl == pytest.approx(MG * VP.l_f / L + VP.m * tel.extra["a_x"] * VP.h / L, rel=1e-2)
    _drive(plant, 1.0, v=2.0)
    assert plant.state[V] == pytest.approx(2.0, abs=2e-3)  # and settles on the target


def test_wheel_speeds_stay_within_the_motor_limit_and_the_turn_keeps_priority():
    plant = FourWheelPlant(P)
    plant.reset(_z(2.0))
    top = []
    _drive(plant, 3.0, v=3.5, each=lambda p: top.append(max(map(abs, p.telemetry().extra["wheel_speeds"]))))
    assert max(top) <= U_MAX + 1e-12
    assert plant.state[V] == pytest.approx(U_MAX, abs=0.01)  # straight: as fast as the wheels turn
    _drive(plant, 3.0, v=3.5, psi_dot=1.0, each=lambda p: top.append(max(map(abs, p.telemetry().extra["wheel_speeds"]))))
    assert max(top) <= U_MAX + 1e-12
    assert plant.state[PSI_DOT] > 0.85  # the robot slows down to make room for the turn
    assert plant.state[V] < U_MAX - 0.2


def test_steady_skid_steer_turn_is_slower_than_kinematic_and_ltr_from_loads_matches_eq_ltr():
    # constant differential speed (no yaw feedback): Omega = (u_R - u_L)/w held fixed
    p = with_overrides(P, {"fourwheel": {"yaw_kp": 0.0}})
    plant = FourWheelPlant(p)
    plant.reset(_z(1.5))
    _drive(plant, 3.0, psi_dot=1.0)
    rates = []
    _drive(plant, 0.5, v=1.5, psi_dot=1.0, each=lambda q: rates.append(q.state[PSI_DOT]))
    tel, z = plant.telemetry(), plant.state
    u = tel.extra["wheel_speeds"]
    omega = (u[0] - u[1]) / VP.w
    assert omega == pytest.approx(P.delivery.m_psi * FW.skid_factor * 1.0, rel=1e-9)
    assert max(rates) - min(rates) < 1e-4  # steady
    assert 0.3 * omega < z[PSI_DOT] < omega / 1.2  # below the kinematic yaw rate: the tires scrub
    fx = tel.extra["fx"]
    assert fx[0] > 0 and fx[2] > 0 and fx[1] < 0 and fx[3] < 0  # outer wheels push, inner brake
    loads = tel.wheel_loads
    ltr = _ltr_from_loads(loads)
    assert ltr == pytest.approx(tel.ltr, abs=1e-12) and ltr > 0.05  # the right (outer) wheels carry more
    assert ltr == pytest.approx(_eq_ltr(tel.a_y, z[THETA]), rel=2e-3)
    assert (loads[0] - loads[1]) / (loads[0] + loads[1]) == pytest.approx(ltr, rel=1e-9)
    assert (loads[2] - loads[3]) / (loads[2] + loads[3]) == pytest.approx(ltr, rel=1e-9)
    # a_y is the CG's: v psi_dot in a steady turn (v_y constant)
    assert tel.a_y == pytest.approx(z[V] * z[PSI_DOT], rel=1e-2)
    # the sum of the wheels' forces is the body's acceleration in the steady (rotating) frame
    assert sum(tel.extra["fy"]) / VP.m == pytest.approx(z[PSI_DOT] * z[V], rel=1e-2)


def test_yaw_feedback_brings_the_yaw_rate_closer_to_the_target():
    rates = {}
    for k_r in (0.0, FW.yaw_kp):
        plant = FourWheelPlant(with_overrides(P, {"fourwheel": {"yaw_kp": k_r}}))
        plant.reset(_z(1.5))
        _drive(plant, 3.0, psi_dot=0.8)
        rates[k_r] = plant.state[PSI_DOT]
    assert rates[0.0] < rates[FW.yaw_kp] < 0.8
    # the delivery gain is kept: without feedback the yaw rate falls short by about g_psi chi / S
    assert rates[0.0] == pytest.approx(P.delivery.m_psi * 0.8, rel=0.15)


def test_level_stance_rolls_outward_and_leaning_to_theta_star_removes_most_ltr():
    level = FourWheelPlant(P)
    level.reset(_z(2.0))
    _drive(level, 3.0, psi_dot=0.8)
    lean = FourWheelPlant(P)
    lean.reset(_z(2.0))
    _drive(lean, 3.0, psi_dot=0.8, lean="star")
    zl, zs = level.state, lean.state
    assert zl[THETA] > 0.0  # legs are stiff, not rigid: the body rolls a little outward
    # static suspension deflection m a_y h / (I_x wn^2) is a few hundredths of a rad
    a_y = level.telemetry().a_y
    assert zl[THETA] == pytest.approx(VP.m * a_y * VP.h / (VP.i_x * FW.roll_wn**2), rel=0.1)
    assert zs[THETA] < -0.1  # leaning into the left turn
    assert abs(lean.telemetry().ltr) < 0.1 * abs(level.telemetry().ltr)
    assert lean.telemetry().a_y == pytest.approx(a_y, rel=0.05)  # at matched lateral acceleration


def test_leaning_in_keeps_the_inner_wheels_loaded_and_raises_the_yaw_rate_near_the_grip_limit():
    # Same command (1.5 m/s, 2 rad/s: far more than the tires give without sliding). Holding
    # the speed makes the wheel pair's forces nearly equal and opposite, so the yaw pair is
    # capped by the lighter (inner) side's friction: leaning out unloads it and the turn
    # collapses; leaning to theta* loads it evenly and turns faster than the level stance.
    out = {}
    for name, lean in (("out", 0.3), ("level", 0.0), ("star", "star")):
        plant = FourWheelPlant(P)
        plant.reset(_z(1.5))
        _drive(plant, 3.0, v=1.5, psi_dot=2.0, lean=lean)
        assert not plant.rolled_over
        tel = plant.telemetry()
        out[name] = (plant.state[PSI_DOT], tel.ltr, tel.extra["saturated"])
    assert out["out"][1] > out["level"][1] > 0.3 > abs(out["star"][1])
    assert all(out["level"][2][i] for i in (1, 3))  # the inner wheels slide at the level stance
    assert out["star"][0] > 1.02 * out["level"][0] > 2.0 * out["out"][0]


def test_combined_force_of_each_wheel_stays_within_mu_n():
    worst, saturated = [0.0], [0]

    def check(plant):
        tel = plant.telemetry()
        for fx, fy, n in zip(tel.extra["fx"], tel.extra["fy"], tel.wheel_loads):
            f = math.hypot(fx, fy)
            assert f <= _mu(n) * n * (1.0 + 1e-9) + 1e-9
            if f >= 0.99 * _mu(n) * n:
                saturated[0] += 1
            worst[0] = max(worst[0], f / (_mu(n) * n) if n > 0 else 0.0)

    plant = FourWheelPlant(P)
    plant.reset(_z(2.0))
    for k in range(6):  # hard slalom with braking and acceleration
        _drive(plant, 0.5, v=(2.5 if k % 3 else 0.8), psi_dot=(2.5 if k % 2 == 0 else -2.5), each=check)
    assert saturated[0] > 100  # the limit was reached, so the check meant something
    assert worst[0] <= 1.0 + 1e-9


def test_small_slip_reproduces_the_paper_bicycle():
    # Small slips: the brush tire is linear, per-wheel stiffness proportional to load adds up to
    # the paper's C_af, C_ar, and the wheels' longitudinal yaw moment plays M_psi.
    for v, beta_tol in ((1.0, 3e-2), (2.0, None)):
        four = FourWheelPlant(P)
        four.reset(_z(v))
        _drive(four, 3.0, psi_dot=0.01)
        m_z = four.telemetry().extra["m_z_wheels"]
        bike = BicyclePlant(P, roll_model="suspension")
        bike.reset(_z(four.state[V]))
        for _ in range(int(3.0 / DT)):
            bike.step(LowLevelCommand(m_psi=m_z / P.delivery.m_psi), DT)
        assert four.state[PSI_DOT] == pytest.approx(bike.state[PSI_DOT], rel=0.02)
        if beta_tol is None:  # at 2 m/s the paper's steady beta is ~0: compare absolutely
            assert four.state[BETA] == pytest.approx(bike.state[BETA], abs=2e-5)
        else:
            assert four.state[BETA] == pytest.approx(bike.state[BETA], rel=beta_tol)


def test_lift_off_is_reported_once_and_a_held_tip_rolls_over():
    # A hard left turn (2 m/s at 2 rad/s) with the legs leaning the body outward.
    plant = FourWheelPlant(P)
    plant.reset(_z(2.0, psi_dot=2.0, theta=0.37, beta=-0.1))
    events, ltrs = [], []

    def log(p):
        events.extend(p.pop_events())
        ltrs.append(p.telemetry().ltr)

    _drive(plant, 3.0, psi_dot=2.0, lean=0.37, each=log)
    kinds = [e.kind for e in events]
    lifts = [e.detail.split()[0] for e in events if e.kind == "lift_off"]
    assert sorted(lifts) == ["FL", "RL"]  # the inner (left) wheels, once each
    assert max(ltrs) == pytest.approx(1.0)  # clipped: a lifted wheel carries nothing
    assert plant.rolled_over and kinds.count("rollover") == 1
    assert kinds.index("rollover") > kinds.index("lift_off")
    assert plant.state[THETA] > 0.37  # tipping towards the outside


def test_a_short_lift_off_lands_again():
    plant = FourWheelPlant(P)
    plant.reset(_z(2.5, psi_dot=1.5, theta=0.37, beta=-0.1))
    events = []
    _drive(plant, 3.0, psi_dot=0.0, lean=0.37, each=lambda p: events.extend(p.pop_events()))
    assert any(e.kind == "lift_off" for e in events)
    assert not plant.rolled_over
    assert plant.telemetry().extra["tip_angle"] == 0.0
    assert all(n > 0.0 for n in plant.telemetry().wheel_loads)


def test_lean_target_is_limited_by_the_leg_stroke_and_m_theta_a_x_m_psi_are_not_applied():
    plant = FourWheelPlant(P)
    plant.reset(_z(1.0))
    _drive(plant, 2.0, lean=-1.0)
    lim = FW.lean_max
    assert -lim - 0.1 < plant.state[THETA] < -lim + 1e-6  # at the stroke limit (plus gravity sag)
    assert not plant.rolled_over
    plant.reset(_z(1.0))
    _drive(plant, 1.0, m_theta=15.0, a_x=2.0, m_psi=50.0)  # only the targets drive the wheels
    z = plant.state
    assert z[THETA] == pytest.approx(0.0, abs=1e-9)
    assert z[V] == pytest.approx(1.0, abs=1e-6) and z[PSI_DOT] == pytest.approx(0.0, abs=1e-9)


def test_state_conventions():
    plant = FourWheelPlant(P)
    z0 = np.array([1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 1.5, 0.1])
    plant.reset(z0)
    assert np.allclose(plant.state, z0)  # v = forward speed, beta = atan2(v_lat, v_long)
    before = plant.state
    plant.step(LowLevelCommand(v_target=1.5), 1e-5)
    after = plant.state
    heading = math.atan2(after[Y] - before[Y], after[X] - before[X])
    assert heading == pytest.approx(z0[PSI] + z0[BETA], abs=1e-4)  # velocity along psi + beta
    speed = math.hypot(after[Y] - before[Y], after[X] - before[X]) / 1e-5
    assert speed == pytest.approx(1.5 / math.cos(0.1), rel=1e-4)
    # left turn: psi_dot > 0, a_y > 0, and theta* < 0 is leaning left (into the turn)
    plant.reset(_z(2.0))
    _drive(plant, 2.0, psi_dot=0.5, lean="star")
    z, tel = plant.state, plant.telemetry()
    assert z[PSI_DOT] > 0 and tel.a_y > 0 and z[THETA] < 0
    assert z[PSI] > 0 and z[Y] > 0
    u = tel.extra["wheel_speeds"]
    assert u[0] > u[1] and u[2] > u[3]  # right wheels faster in a left turn


def test_step_is_deterministic():
    runs = []
    for _ in range(2):
        plant = FourWheelPlant(P, seed=1)
        plant.reset(_z(2.0))
        out = []
        for k in range(1500):
            plant.step(LowLevelCommand(v_target=1.5 + math.sin(k * 0.01), psi_dot_target=2.0 * math.sin(k * 0.004),
                                       lean_target=0.2 * math.cos(k * 0.003)), DT)
            out.append((*plant.state, plant.telemetry().ltr))
        runs.append(np.array(out))
    assert np.array_equal(runs[0], runs[1])


def test_2ms_steps_agree_with_fine_steps():
    # The linearly implicit step is first order; it must stay close to a 10x finer integration
    # through a hard transient (speed change, turn-in near the grip limit, lean).
    def run(dt):
        plant = FourWheelPlant(P)
        plant.reset(_z(1.0))
        for k in range(int(round(1.5 / dt))):
            t = k * dt
            plant.step(LowLevelCommand(v_target=2.0, psi_dot_target=2.0 if t > 0.3 else 0.0,
                                       lean_target=-0.2 if t > 0.5 else 0.0), dt)
        return plant.state

    coarse, fine = run(DT), run(DT / 10)
    assert np.allclose(coarse[[PSI_DOT, V, BETA, THETA]], fine[[PSI_DOT, V, BETA, THETA]], atol=0.02)
    assert math.hypot(coarse[X] - fine[X], coarse[Y] - fine[Y]) < 0.02


def test_low_speed_is_stable_under_the_slip_guard():
    # Below v_guard the slip denominators are frozen and the tires are stiffest (~1000/s,
    # beyond explicit Euler at 2 ms): a slow sideways slide must die out without ringing.
    plant = FourWheelPlant(P)
    plant.reset(_z(0.08, psi_dot=0.3, beta=0.3))
    v_y, r = [], []
    for _ in range(200):
        plant.step(LowLevelCommand(v_target=0.08), DT)
        z = plant.state
        v_y.append(z[V] * math.tan(z[BETA]))
        r.append(z[PSI_DOT])
    for x in (np.array(v_y), np.array(r)):
        assert np.count_nonzero(np.diff(np.sign(x))) <= 5
        assert abs(x[-1]) < 1e-3 * abs(x[0])


def test_standing_start_and_turning_on_the_spot_are_smooth():
    plant = FourWheelPlant(P)
    plant.reset(_z(0.0))
    _drive(plant, 1.0, v=0.0)
    assert np.allclose(plant.state, 0.0, atol=1e-12)  # standing still stays still
    speeds = []
    _drive(plant, 1.5, v=1.0, each=lambda p: speeds.append(p.state[V]))
    assert np.all(np.diff(speeds) >= -1e-9)  # no ringing at the guard
    assert speeds[-1] == pytest.approx(1.0, abs=0.01)
    plant.reset(_z(0.0))
    rates = []
    _drive(plant, 2.0, v=0.0, psi_dot=1.0, each=lambda p: rates.append(p.state[PSI_DOT]))
    z = plant.state
    assert np.all(np.isfinite(z)) and abs(z[V]) < 0.05 and abs(z[X]) < 0.05  # on the spot
    assert np.all(np.diff(rates) >= -1e-9) and 0.5 < rates[-1] < 1.0


def test_friction_caps_the_lateral_acceleration_and_slippery_floors_slide_out():
    # The horizontal force of four tires is at most sum mu_i N_i <= mu m g (load sensitivity
    # only lowers it), so |a| <= mu g at every step; on a slippery floor the same hard command
    # makes the body slide outward (large |beta|), on a grippy one it tracks with little slip.
    beta, a_y = {}, {}
    for mu in (0.3, 1.0):
        plant = FourWheelPlant(with_overrides(P, {"fourwheel": {"mu": mu}}))
        plant.reset(_z(1.5))
        peak = [0.0]

        def check(p, mu=mu, peak=peak):
            tel = p.telemetry()
            a = math.hypot(tel.extra["a_x"], tel.a_y)
            assert a <= mu * VP.g * (1.0 + 1e-9)
            peak[0] = max(peak[0], a)

        _drive(plant, 4.0, v=1.5, psi_dot=2.0, each=check)
        beta[mu], a_y[mu] = plant.state[BETA], plant.telemetry().a_y
        if mu == 0.3:
            assert peak[0] > 0.8 * mu * VP.g  # the cap was approached, so the check meant something
    assert beta[0.3] < 2.0 * beta[1.0] < 0.0  # sliding out (beta < 0 in a left turn)
    assert a_y[1.0] > 1.2 * a_y[0.3]
