"""Model-based low level: the firmware PD law, skid-steer wheel speeds, lean IK (pure parts)."""

import math

import mujoco
import numpy as np
import pytest

from controller.lowlevel.model_based import ModelBasedLowLevel
from controller.robot.legs import (
    LEFT,
    N_LEG,
    JointTargets,
    LegGeometry,
    gravity_torques,
    lean_depths,
    lean_leg_angles,
    leg_fk,
    leg_ik,
    leg_loads,
    pd_torques,
    wheel_surface_speeds,
)
from controller.model import PSI_DOT, THETA, V
from controller.params import Params, with_overrides
from controller.robot import go2w_model as gm
from controller.robot import mjcf
from controller.lowlevel.command import LowLevelCommand

P = Params()


@pytest.fixture(scope="module")
def model():
    return gm.load_model()


@pytest.fixture(scope="module")
def geom(model):
    return LegGeometry.from_model(model)


class StatePlant:
    """What the low level reads from a plant: state z and the joint state (no physics)."""

    def __init__(self, z, q=None):
        self.state = np.asarray(z, dtype=float)
        self._q = np.concatenate([np.tile(P.go2w.stance, 4), np.zeros(4)]) if q is None else q

    def joint_state(self):
        return self._q.copy(), np.zeros(16)


def test_pd_torques_is_the_pd_law_clipped_per_actuator():
    rng = np.random.default_rng(0)
    q, qd, q_des, qd_des = (rng.normal(size=16) for _ in range(4))
    kp, kd = rng.uniform(0, 50, 16), rng.uniform(0, 5, 16)
    raw = kp * (q_des - q) + kd * (qd_des - qd)
    big = np.full(16, 1e9)
    assert np.allclose(pd_torques(q, qd, q_des, qd_des, kp, kd, big), raw)
    tau_max = np.r_[np.full(12, 0.5), np.full(4, 2.0)]
    tau = pd_torques(q, qd, q_des, qd_des, kp, kd, tau_max)
    assert np.all(np.abs(tau) <= tau_max + 1e-12)
    clipped = np.abs(raw) > tau_max
    assert np.any(clipped & (raw > 0)) and np.any(clipped & (raw < 0))  # both signs exercised
    assert np.allclose(tau[clipped], np.sign(raw[clipped]) * tau_max[clipped])
    assert np.allclose(tau[~clipped], raw[~clipped])


def test_pd_torques_pads_short_position_targets_with_no_position_term():
    q = np.arange(16, dtype=float)
    kp = np.full(16, 10.0)
    tau = pd_torques(q, np.zeros(16), q[:12] + 1.0, np.ones(16), kp, np.ones(16), np.full(16, 1e9))
    assert np.allclose(tau[:12], 10.0 + 1.0)
    assert np.allclose(tau[12:], 1.0)  # wheels: velocity term only, whatever kp says


def test_joint_targets_check_shapes_and_are_read_only():
    t = JointTargets(np.zeros(12), np.zeros(16), np.zeros(16), np.zeros(16))
    with pytest.raises(ValueError):
        JointTargets(np.zeros(16), np.zeros(16), np.zeros(16), np.zeros(16))
    with pytest.raises(ValueError):
        t.q_des[0] = 1.0


def test_geometry_read_off_our_model(geom):
    p = P.go2w
    assert geom.thigh_length == pytest.approx(p.thigh_length_m, abs=1e-6)
    assert geom.calf_length == pytest.approx(p.calf_length_m, abs=1e-6)
    assert geom.wheel_radius == pytest.approx(p.wheel_radius_m, abs=1e-6)
    half = p.hip_offset_m[1] + p.thigh_offset_y_m + p.wheel_offset_y_m
    assert geom.feet_width == pytest.approx(2 * half, abs=1e-6)
    assert np.allclose(np.sign(geom.wheel_y), np.where(LEFT, 1, -1))
    assert geom.wheel_sign == (1.0, 1.0, 1.0, 1.0)  # + joint speed rolls forward on ours
    x0, h0 = geom.stance_axle
    assert abs(x0) < 0.01 and h0 == pytest.approx(mjcf.stance_base_height(p) - p.wheel_radius_m, abs=1e-6)


def test_leg_ik_inverts_leg_fk(geom):
    l1, l2 = geom.thigh_length, geom.calf_length
    q1, q2 = np.array([0.3, 0.67, 1.0]), np.array([-1.8, -1.3, -0.9])
    x, h = leg_fk(q1, q2, l1, l2)
    r1, r2 = leg_ik(x, h, l1, l2)
    assert np.allclose(r1, q1) and np.allclose(r2, q2)


def test_level_stance_is_symmetric_and_is_the_nominal_stance(geom):
    q = lean_leg_angles(0.0, geom)
    legs = q.reshape(4, 3)
    assert np.allclose(legs, legs[0])  # all four legs alike
    assert np.allclose(legs[0], P.go2w.stance, atol=1e-9)


@pytest.mark.parametrize("theta", [-0.3, -0.15, 0.1, 0.25])
def test_lean_sets_the_axle_depths_by_forward_kinematics(geom, theta):
    q = lean_leg_angles(theta, geom)
    x, h = leg_fk(q[1::3], q[2::3], geom.thigh_length, geom.calf_length)
    half = 0.5 * geom.feet_width * math.tan(theta)
    _, h0 = geom.stance_axle
    # left minus right axle depth = w tan(theta) (the tires on level ground)
    assert np.allclose(h[LEFT] - h[~LEFT], 2 * half, atol=1e-6)
    if abs(theta) <= 0.15:  # small leans stay centered on the stance depth
        assert np.allclose(h[LEFT], h0 + half, atol=1e-6)
        assert np.allclose(h[~LEFT], h0 - half, atol=1e-6)
    else:  # the longer leg would pass the knee's stretch limit: both lowered together
        assert np.all(h <= h0 + abs(half) - 1e-3)
    assert np.allclose(x, geom.stance_axle[0], atol=1e-9)  # fore-aft offset kept
    if theta < 0:  # a left lean shortens the left legs
        assert np.all(h[LEFT] < h[~LEFT])


def test_lean_puts_all_tires_on_level_ground_in_mujoco(model, geom):
    """Trunk rolled by theta, legs at the lean pose: the four tire bottoms are at one height."""
    theta = -0.25
    data = mujoco.MjData(model)
    data.qpos[gm.joint_qpos_ids(model)[:N_LEG]] = lean_leg_angles(theta, geom)
    base = gm.free_joint_qpos_id(model)
    data.qpos[base:base + 3] = (0, 0, 1.0)
    data.qpos[base + 3:base + 7] = (math.cos(theta / 2), math.sin(theta / 2), 0, 0)
    mujoco.mj_kinematics(model, data)
    floor = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    gaps = [mujoco.mj_geomDistance(model, data, gs[0], floor, 5.0, None) for gs in gm.wheel_geom_ids(model)]
    # a tilted flat tire touches with its edge: allow its half width * sin(theta)
    assert max(gaps) - min(gaps) < 0.5 * P.go2w.wheel_width_m * abs(math.sin(theta)) + 2e-3
    level = mujoco.MjData(model)
    level.qpos[:] = data.qpos
    level.qpos[gm.joint_qpos_ids(model)[:N_LEG]] = lean_leg_angles(0.0, geom)  # same roll, level legs
    mujoco.mj_kinematics(model, level)
    gaps_level = [mujoco.mj_geomDistance(model, level, gs[0], floor, 5.0, None) for gs in gm.wheel_geom_ids(model)]
    assert max(gaps_level) - min(gaps_level) > 0.05  # without the lean IK they would not be


def test_lean_beyond_the_knee_stretch_lowers_both_sides_and_keeps_the_difference(geom):
    theta = -0.45
    h = lean_depths(theta, geom)
    assert h[~LEFT][0] - h[LEFT][0] == pytest.approx(geom.feet_width * math.tan(-theta), abs=1e-6)
    q = lean_leg_angles(theta, geom)
    assert np.all(q >= np.asarray(geom.leg_lower) - 1e-12) and np.all(q <= np.asarray(geom.leg_upper) + 1e-12)
    assert np.all(q[2::3] <= geom.leg_upper[2] - 0.05 + 1e-9)  # knee margin kept


def test_wheel_speeds_straight_are_equal_and_v_over_r(geom):
    ll = ModelBasedLowLevel(P, geom)
    z = np.zeros(8)
    z[V] = 1.2
    t = ll.update(LowLevelCommand(v_target=1.2, psi_dot_target=0.0), StatePlant(z))
    assert np.allclose(t.wheel_speeds, 1.2 / geom.wheel_radius)
    assert np.all(t.kp[12:] == 0.0) and np.all(t.kd[12:] > 0.0)
    assert np.all(t.qd_des[:12] == 0.0)


def test_left_yaw_rate_makes_the_right_wheels_faster(geom):
    ll = ModelBasedLowLevel(P, geom)
    z = np.zeros(8)
    z[V], z[PSI_DOT] = 1.0, 0.8  # measured = commanded: the PI trims add nothing
    w = ll.update(LowLevelCommand(v_target=1.0, psi_dot_target=0.8), StatePlant(z)).wheel_speeds
    fr, fl, rr, rl = w
    assert fr > fl and rr > rl
    assert fr == pytest.approx(rr) and fl == pytest.approx(rl)
    # differential = psi_dot * k_w * track / r
    expect = 0.8 * P.model_based.skid_width_factor * geom.feet_width / geom.wheel_radius
    assert fr - fl == pytest.approx(expect, rel=1e-6)
    assert np.mean(w) == pytest.approx(1.0 / geom.wheel_radius)


def test_yaw_rate_feedback_adds_differential_when_the_robot_under_turns(geom):
    z = np.zeros(8)
    z[V] = 1.0
    ll = ModelBasedLowLevel(P, geom)
    tracked = ll.update(LowLevelCommand(v_target=1.0, psi_dot_target=0.8), StatePlant(np.r_[z[:3], 0.8, z[4:]]))
    ll = ModelBasedLowLevel(P, geom)
    lagging = ll.update(LowLevelCommand(v_target=1.0, psi_dot_target=0.8), StatePlant(z))  # not yawing yet
    d = lambda t: t.wheel_speeds[0] - t.wheel_speeds[1]  # noqa: E731
    assert d(lagging) > d(tracked) > 0


def test_surface_speeds_formula(geom):
    s = wheel_surface_speeds(2.0, 1.0, geom, 1.5)
    assert np.allclose(s, 2.0 - 1.5 * np.asarray(geom.wheel_y))


def test_roll_off_gives_a_level_symmetric_stance_and_roll_on_shortens_the_left_legs(geom):
    z = np.zeros(8)
    z[V] = 1.5
    ll = ModelBasedLowLevel(P, geom)
    off = ll.update(LowLevelCommand(v_target=1.5, lean_target=0.0), StatePlant(z)).q_des.reshape(4, 3)
    assert np.allclose(off[LEFT], off[~LEFT])
    lean = -0.2
    z[THETA] = lean  # at the target: the roll PI adds nothing
    ll = ModelBasedLowLevel(P, geom)
    on = ll.update(LowLevelCommand(v_target=1.5, lean_target=lean), StatePlant(z)).q_des
    _, h = leg_fk(on[1::3], on[2::3], geom.thigh_length, geom.calf_length)
    assert np.all(h[LEFT] < h[~LEFT])


def test_gravity_precompensation_offsets_by_the_static_torque_over_kp(geom):
    no_comp = with_overrides(P, {"model_based": {"gravity_comp": 0.0, "leg_ki": 0.0}})
    comp = with_overrides(P, {"model_based": {"leg_ki": 0.0}})
    z = np.zeros(8)
    a = ModelBasedLowLevel(no_comp, geom).update(LowLevelCommand(), StatePlant(z)).q_des
    b = ModelBasedLowLevel(comp, geom).update(LowLevelCommand(), StatePlant(z)).q_des
    tau = gravity_torques(a, geom, geom.mass * geom.g / 4)
    assert np.allclose(b - a, tau / P.model_based.kp_leg)
    assert np.all(b[2::3] > a[2::3])  # the knees are set straighter than the IK: the load bends them back


def test_leg_load_estimate_inverts_the_gravity_torques(geom):
    q = lean_leg_angles(-0.1, geom)
    f = np.array([40.0, 50.0, 60.0, 45.0])
    tau = gravity_torques(q, geom, f)
    est = leg_loads(q, tau, np.zeros(4), geom) - geom.unsprung_mass * geom.g
    assert np.allclose(est, f)


def test_traction_cap_keeps_the_thigh_within_its_limit_by_the_leg_lever(geom):
    tau_max = np.r_[np.tile([23.7, 23.7, 45.43], 4), np.full(4, 15.0)]
    ll = ModelBasedLowLevel(P, geom, tau_max)
    q = lean_leg_angles(-0.2, geom)  # left legs short, right legs long
    cap = ll.traction_caps(q)
    _, h = leg_fk(q[1::3], q[2::3], geom.thigh_length, geom.calf_length)
    # the tire force tau_w / r times the lever h + r is exactly the thigh's limit at the cap
    assert np.allclose(cap / geom.wheel_radius * (h + geom.wheel_radius), P.model_based.traction_share * 23.7)
    assert np.all(cap[LEFT] > cap[~LEFT])  # a longer leg is a longer lever: less traction
    assert np.all(ModelBasedLowLevel(P, geom).traction_caps(q) == np.inf)  # no motor limits: no cap


def test_traction_cap_clips_the_wheel_pd_torque_when_the_command_jumps(geom):
    tau_max = np.r_[np.tile([23.7, 23.7, 45.43], 4), np.full(4, 15.0)]
    z = np.zeros(8)
    cmd = LowLevelCommand(v_target=3.0)  # from standstill: the speed loop asks for full torque
    capped = ModelBasedLowLevel(P, geom, tau_max)
    t = capped.update(cmd, StatePlant(z))
    q = np.concatenate([np.tile(P.go2w.stance, 4), np.zeros(4)])
    tau = pd_torques(q, np.zeros(16), t.q_des, t.qd_des, t.kp, t.kd, tau_max)[12:]
    assert np.allclose(np.abs(tau), capped.last["traction_cap"])
    free = ModelBasedLowLevel(with_overrides(P, {"model_based": {"traction_share": 0.0}}), geom, tau_max)
    t_free = free.update(cmd, StatePlant(z))
    tau_free = pd_torques(q, np.zeros(16), t_free.q_des, t_free.qd_des, t_free.kp, t_free.kd, tau_max)[12:]
    assert np.all(np.abs(tau_free) > np.abs(tau))


def test_target_filter_is_a_first_order_low_pass(geom):
    ll = ModelBasedLowLevel(P, geom)
    tau_f, dt = P.model_based.target_filter_s, 1.0 / P.rates.policy_hz
    assert ll.smooth_targets(LowLevelCommand(lean_target=0.0, v_target=1.0)) == (0.0, 1.0, 0.0)  # starts at the first
    a = dt / tau_f
    for k in range(1, 6):
        lean, v, r = ll.smooth_targets(LowLevelCommand(lean_target=-0.3, v_target=2.0, psi_dot_target=1.0))
        assert lean == pytest.approx(-0.3 * (1 - (1 - a) ** k))
        assert v == pytest.approx(2.0 - (1 - a) ** k)
        assert r == pytest.approx(1 - (1 - a) ** k)
    off = ModelBasedLowLevel(with_overrides(P, {"model_based": {"target_filter_s": 0.0}}), geom)
    off.smooth_targets(LowLevelCommand())
    assert off.smooth_targets(LowLevelCommand(lean_target=-0.3)) == (-0.3, 0.0, 0.0)
