"""The RL env's reward terms (the paper's table, one per row) and the delivered command."""

import dataclasses
import math

import numpy as np
import pytest

from controller.model import A_X, M_PSI, M_THETA, PSI_DOT, V, discrete_step, lateral_accel
from controller.params import Params
from controller.rl import rewards as rw
from controller.sysid.delivered import delivered_command, delivered_step, heading_lateral_accel
from controller.rl.env_config import EnvConfig

P = Params()
DT = 0.02
CFG = EnvConfig()
TERMS = {t.name: t for t in rw.reward_terms(P.rl.rewards, CFG.sigma, CFG.foot_force_threshold_n)}


def state(b=2, **kw) -> rw.RewardState:
    """A robot standing level and still, commanded nothing, delivering nothing; kw overrides."""
    stance = np.tile(P.go2w.stance, 4)
    base = dict(command=np.zeros((b, 3)), delivered=np.zeros((b, 3)), gravity_b=np.tile([0.0, 0.0, -1.0], (b, 1)),
                lin_vel_b=np.zeros((b, 3)), ang_vel_b=np.zeros((b, 3)), leg_q=np.tile(stance, (b, 1)),
                leg_qd=np.zeros((b, 12)), leg_tau=np.zeros((b, 12)), action=np.zeros((b, 16)),
                last_action=np.zeros((b, 16)), non_foot_contacts=np.zeros(b), foot_force=np.full((b, 4), 45.0))
    base.update({k: np.asarray(v, dtype=float) for k, v in kw.items()})
    return rw.RewardState(**base)


def value(name, s) -> np.ndarray:
    total, per = rw.total_reward([TERMS[name]], s, DT)
    return per[name]


def test_every_table_row_is_one_term_weighted_from_the_params():
    rows = [f.name for f in dataclasses.fields(P.rl.rewards)]
    assert list(TERMS) == rows
    for name in rows:
        assert TERMS[name].weight == getattr(P.rl.rewards, name)
    changed = dataclasses.replace(P.rl.rewards, upright=7.0)
    assert {t.name: t.weight for t in rw.reward_terms(changed, CFG.sigma, 100.0)}["upright"] == 7.0


def test_tracking_is_the_full_weight_when_delivered_and_falls_off_with_the_error():
    for k, name in enumerate(("a_x_tracking", "m_psi_tracking", "m_theta_tracking")):
        cmd = np.zeros((2, 3))
        cmd[:, k] = 1.0
        delivered = cmd.copy()
        delivered[1, k] += CFG.sigma[k]  # one sigma off
        v = value(name, state(command=cmd, delivered=delivered))
        w = getattr(P.rl.rewards, name)
        assert v[0] == pytest.approx(w * DT)
        assert v[1] == pytest.approx(w * DT * math.exp(-1.0))
        assert w > 0


def test_upright_is_one_level_and_zero_on_the_side():
    g = np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0]])  # level; rolled 90 degrees
    assert value("upright", state(gravity_b=g)) == pytest.approx([1.0 * DT, 0.0])


def test_velocity_penalties_are_squares_with_negative_weights():
    v = value("lin_vel_z", state(lin_vel_b=[[0, 0, 0], [5.0, 1.0, 0.5]]))
    assert v[0] == 0.0 and v[1] == pytest.approx(-2.0 * 0.25 * DT)
    w = value("ang_vel_xy", state(ang_vel_b=[[0, 0, 3.0], [0.3, 0.4, 3.0]]))  # yaw rate is free
    assert w[0] == 0.0 and w[1] == pytest.approx(-0.05 * 0.25 * DT)


def test_torque_and_power_penalties():
    tau = np.zeros((2, 12))
    tau[1, 1] = 10.0
    qd = np.zeros((2, 12))
    qd[1, 1] = -2.0  # negative power counts too (|tau qd|)
    assert value("leg_torques_l2", state(leg_tau=tau)) == pytest.approx([0.0, -2.5e-5 * 100 * DT])
    assert value("leg_power", state(leg_tau=tau, leg_qd=qd)) == pytest.approx([0.0, -2.0e-5 * 20 * DT])


def test_symmetric_legs_give_no_symmetry_penalty_and_a_lean_does():
    stance = np.tile(P.go2w.stance, 4)
    mirrored = stance.copy()
    mirrored[[0, 9]] = (0.1, -0.1)  # FR and RL hips abducted as mirror images
    lean = stance.copy()
    lean[[1, 2]] += 0.2  # the FR leg alone moves
    v = value("diagonal_symmetry", state(b=3, leg_q=np.stack([stance, mirrored, lean])))
    assert v[0] == 0.0 and v[1] == pytest.approx(0.0)
    assert v[2] == pytest.approx(-0.05 * (0.04 + 0.04) * DT)


def test_action_rate_penalty():
    a = np.zeros((2, 16))
    a[1, 3] = 0.5
    assert value("action_rate_l2", state(action=a)) == pytest.approx([0.0, -0.01 * 0.25 * DT])


def test_a_non_foot_contact_costs_twelve_times_dt():
    v = value("non_foot_contact", state(non_foot_contacts=[0, 1]))
    assert v == pytest.approx([0.0, -12.0 * DT])


def test_foot_force_is_penalized_above_the_threshold_only():
    f = np.array([[45.0] * 4, [45.0, 45.0, 45.0, CFG.foot_force_threshold_n + 50.0]])
    assert value("foot_contact_force", state(foot_force=f)) == pytest.approx([0.0, -1.5e-4 * 50.0 * DT])


def test_total_is_the_sum_of_the_terms():
    s = state(command=[[1.0, 2.0, 3.0]] * 2, delivered=[[0.5, 2.0, 1.0]] * 2, non_foot_contacts=[0, 2])
    total, per = rw.total_reward(list(TERMS.values()), s, DT)
    assert total == pytest.approx(np.sum(list(per.values()), axis=0))
    assert total[0] - total[1] == pytest.approx(2 * 12.0 * DT)


# --------------------------------------------------------------------------- delivered command


def _trajectory(u_of_t, n=200, dt=0.01):
    z = np.zeros(8)
    z[V], z[PSI_DOT] = 1.5, 0.3
    zs, us = [z], []
    for k in range(n):
        u = u_of_t(k * dt)
        us.append(u)
        zs.append(np.asarray(discrete_step(zs[-1], u, P.vehicle, dt, P.mpc.scheme), dtype=float))
    return np.array(zs), np.array(us), dt


def _u(t):
    return np.array([0.5 * math.sin(t), 8.0 + 4.0 * math.cos(2 * t), -5.0 + 3.0 * math.sin(3 * t)])


def test_delivered_command_recovers_u_from_the_papers_model():
    zs, us, dt = _trajectory(_u)
    # the model holds u_k over [t_k, t_k+1]: around sample k the motion is driven by u_k-1, then u_k
    u_ref = 0.5 * (us[:-1] + us[1:])
    z = zs[1:-1]
    a_y = lateral_accel(z[:, 7], z[:, PSI_DOT], z[:, V], u_ref[:, M_PSI], P.vehicle)
    got = delivered_command(zs[:-2], z, zs[2:], a_y, dt, P.vehicle)
    err = np.abs(got - u_ref)[10:]  # after the stiff lateral/roll modes' start transient (~0.1 s)
    assert np.ptp(u_ref, axis=0).min() > 0.4  # the inputs vary far more than the tolerances
    assert err[:, A_X].max() < 1e-3  # m/s^2
    assert err[:, M_PSI].max() < 0.05  # N m, of 4-12
    assert err[:, M_THETA].max() < 0.05  # N m, of -8..-2


def test_one_sided_delivered_command_recovers_u_over_each_step():
    zs, us, dt = _trajectory(_u)
    z_mid = 0.5 * (zs[:-1] + zs[1:])
    a_y = lateral_accel(z_mid[:, 7], z_mid[:, PSI_DOT], z_mid[:, V], us[:, M_PSI], P.vehicle)
    err = np.abs(delivered_step(zs[:-1], zs[1:], a_y, dt, P.vehicle) - us)[10:]
    assert err[:, A_X].max() < 1e-3 and err[:, M_PSI].max() < 0.05 and err[:, M_THETA].max() < 0.05
    # the same motion read as another command is off: the check can tell them apart
    assert np.abs(delivered_step(zs[:-1], zs[1:], a_y, dt, P.vehicle) - (us + [0.2, 1.0, 1.0])).min(axis=0).min() > 0.1


def test_heading_lateral_accel_of_a_circle_is_v_squared_over_r():
    r, v, dt = 2.0, 1.5, 0.01
    w = v / r
    psi = np.array([0.3, 0.3 + w * dt])
    vel = np.stack([v * np.cos(psi), v * np.sin(psi)], 1)
    assert heading_lateral_accel(vel[0], vel[1], psi[0], psi[1], dt) == pytest.approx(v * v / r, rel=1e-4)
