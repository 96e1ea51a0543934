"""The paper's model equations, checked against hand arithmetic, and its discretization."""

import math

import casadi as ca
import numpy as np
import pytest

from controller import model as M
from controller.params import Bounds, ModelScheme, VehicleParams

P = VehicleParams()


def test_sideslip_and_yaw_equations_match_hand_values():
    # v = 2, beta = 0.01, psi_dot = 0.5, M_psi = 10, with the paper's table values.
    z = np.array([0, 0, 0, 0.5, 0, 0, 2.0, 0.01])
    u = np.array([0.0, 10.0, 0.0])
    dz = M.f(z, u, P)
    # eq. (beta): -(800+750)/(15*2)*0.01 + ((-800*0.2+750*0.3)/(15*2^2) - 1)*0.5
    beta_dot = -(1550 / 30) * 0.01 + (65 / 60 - 1) * 0.5
    # eq. (psi): (65/2.8)*0.01 - (800*0.04+750*0.09)/(2.8*2)*0.5 + 10/2.8
    psi_ddot = (65 / 2.8) * 0.01 - (99.5 / 5.6) * 0.5 + 10 / 2.8
    assert dz[M.BETA] == pytest.approx(beta_dot, rel=1e-12)
    assert dz[M.PSI_DOT] == pytest.approx(psi_ddot, rel=1e-12)
    assert beta_dot == pytest.approx(-0.475, abs=1e-9)


def test_kinematics_and_speed():
    z = np.array([1.0, 2.0, 0.3, 0.2, 0.0, 0.0, 1.5, 0.05])
    dz = M.f(z, np.array([0.7, 0.0, 0.0]), P)
    assert dz[M.X] == pytest.approx(1.5 * math.cos(0.35))
    assert dz[M.Y] == pytest.approx(1.5 * math.sin(0.35))
    assert dz[M.PSI] == pytest.approx(0.2)
    assert dz[M.V] == pytest.approx(0.7)


def test_roll_equation_uses_lateral_acceleration_of_the_cg():
    z = np.array([0, 0, 0, 0.8, 0.1, 0.0, 2.0, 0.02])
    u = np.array([0.0, 0.0, 5.0])
    dz = M.f(z, u, P)
    a_y = 2.0 * (dz[M.BETA] + 0.8)  # a_y = v (beta_dot + psi_dot)
    theta_ddot = (-15 * 9.81 * 0.4 * math.sin(0.1) - 15 * a_y * 0.4 * math.cos(0.1) + 5.0) / 2.5
    assert dz[M.THETA_DOT] == pytest.approx(theta_ddot, rel=1e-12)
    assert dz[M.THETA] == 0.0
    assert M.lateral_accel(0.02, 0.8, 2.0, 0.0, P) == pytest.approx(a_y)


def test_ltr_formula_and_zero_at_theta_star_in_steady_cornering():
    assert M.ltr(1.0, 0.0, P) == pytest.approx(2 * 0.4 / 0.55 * (1.0 / 9.81))
    v, psi_dot = 1.8, 0.9
    a11, a12, _, _ = M.lateral_coeffs(v, P)
    beta = -a12 * psi_dot / a11  # steady state: beta_dot = 0, so a_y = v psi_dot exactly
    a_y = M.lateral_accel(beta, psi_dot, v, 0.0, P)
    assert a_y == pytest.approx(v * psi_dot, rel=1e-12)
    th = M.theta_star(v, psi_dot, P)
    assert th == pytest.approx(-math.atan(v * psi_dot / 9.81))
    assert M.ltr(a_y, th, P) == pytest.approx(0.0, abs=1e-12)
    assert abs(M.ltr(a_y, 0.0, P)) > 0.2  # and a level body does transfer load


def test_numpy_and_casadi_give_the_same_dynamics():
    z = np.array([0.3, -0.2, 1.0, 0.6, -0.05, 0.2, 1.3, 0.03])
    u = np.array([0.5, 20.0, -3.0])
    zs, us = ca.SX.sym("z", 8), ca.SX.sym("u", 3)
    fc = ca.Function("f", [zs, us], [M.f(zs, us, P)])
    assert np.allclose(np.array(fc(z, u)).ravel(), M.f(z, u, P), rtol=1e-12, atol=1e-12)
    fd = M.casadi_discrete(P, 0.1)
    assert np.allclose(np.array(fd(z, u)).ravel(), M.discrete_step(z, u, P, 0.1), rtol=1e-10, atol=1e-12)


def test_speed_guard_keeps_dynamics_finite_at_standstill():
    z = np.array([0, 0, 0, 0.1, 0, 0, 0.0, 0.05])
    dz = M.f(z, np.array([1.0, 1.0, 0.0]), P)
    assert np.all(np.isfinite(dz))
    # below v_guard the lateral coefficients are those at v_guard
    assert M.lateral_coeffs(0.0, P) == M.lateral_coeffs(P.v_guard, P)


def test_rk4_is_fourth_order():
    # v = 3 m/s: the lateral pair is mild enough for step-halving to be in the asymptotic range.
    z = np.array([0, 0, 0, 0.4, 0.05, 0.0, 3.0, 0.01])
    u = np.array([0.5, 15.0, 2.0])
    exact = M.discrete_step(z, u, P, 0.2, ModelScheme("rk4", 4096))
    errs = [np.linalg.norm(M.discrete_step(z, u, P, 0.2, ModelScheme("rk4", k)) - exact) for k in (32, 64, 128)]
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(3.7 < o < 4.3 for o in orders), orders


def _radius(v, scheme):
    return max(abs(np.linalg.eigvals(M.lateral_jacobian(v, P, 0.1, scheme))))


def test_default_discrete_model_is_stable_over_the_whole_speed_range():
    b = Bounds()
    for v in np.linspace(b.v_min, b.v_max, 28):
        assert _radius(v, ModelScheme()) < 1.0, v


def test_one_rk4_step_over_dt_is_unstable_which_is_why_the_default_is_not_plain_rk4():
    assert _radius(1.5, ModelScheme("rk4", 1)) > 10.0
    assert _radius(0.5, ModelScheme("rk4", 4)) > 1.0
    assert _radius(0.3, ModelScheme("rk4", 16)) < 1.0


def test_exact_lateral_solution_matches_fine_integration():
    # Quasi-steady cornering state (as along a raceline): exp-rk4 vs RK4 with 1 ms steps.
    v, psi_dot = 1.5, 0.9
    a11, a12, _, _ = M.lateral_coeffs(v, P)
    z = np.array([0, 0, 0, psi_dot, -0.1, 0.0, v, -a12 * psi_dot / a11])
    u = np.array([0.5, 60.0, 2.0])
    fine = M.discrete_step(z, u, P, 0.1, ModelScheme("rk4", 100))
    ours = M.discrete_step(z, u, P, 0.1, ModelScheme())
    err = np.abs(ours - fine)
    assert err[[M.X, M.Y]].max() < 2e-3
    assert err[[M.PSI, M.PSI_DOT, M.BETA, M.V]].max() < 5e-3
    assert err[[M.THETA, M.THETA_DOT]].max() < 2e-2


def test_unknown_scheme_is_rejected():
    # The scheme's own rule (controller.params CHOICES): refused before any step is taken.
    with pytest.raises(ValueError, match="must be one of exp-rk4, rk4, got 'euler'"):
        M.discrete_step(np.zeros(8), np.zeros(3), P, 0.1, ModelScheme("euler", 1))
