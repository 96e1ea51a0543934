"""Bicycle plant: delivery gains, noise, roll models, lift-off and rollover events."""

import math

import numpy as np
import pytest

from controller.model import PSI_DOT, THETA, THETA_DOT, V
from controller.params import Params, with_overrides
from controller.registry import make_plant
from controller.lowlevel.command import LowLevelCommand
from controller.plants.bicycle import BicyclePlant

P = Params()


def _drive(plant, cmd, seconds):
    for _ in range(int(round(seconds / P.plant.dt))):
        plant.step(cmd, P.plant.dt)


def test_delivery_gain_scales_longitudinal_acceleration():
    plant = BicyclePlant(P)
    plant.reset(np.array([0, 0, 0, 0, 0, 0, 1.0, 0]))
    _drive(plant, LowLevelCommand(a_x=1.0), 1.0)
    assert plant.state[V] == pytest.approx(1.0 + 0.95 * 1.0, abs=1e-9)
    assert plant.t == pytest.approx(1.0)


def test_yaw_moment_is_under_delivered_by_its_gain():
    full = with_overrides(P, {"delivery": {"m_psi": 1.0}})
    rates = []
    for params in (P, full):
        plant = BicyclePlant(params)
        plant.reset(np.array([0, 0, 0, 0, 0, 0, 1.5, 0]))
        _drive(plant, LowLevelCommand(m_psi=30.0), 2.0)  # settles: steady yaw rate is linear in M_psi
        rates.append(plant.state[PSI_DOT])
    assert rates[0] / rates[1] == pytest.approx(0.76, rel=1e-3)


def test_noise_is_seeded():
    noisy = with_overrides(P, {"plant": {"noise_std": 0.1}})
    runs = []
    for seed in (1, 1, 2):
        plant = BicyclePlant(noisy, seed=seed)
        plant.reset(np.array([0, 0, 0, 0, 0, 0, 1.0, 0]))
        _drive(plant, LowLevelCommand(a_x=1.0, m_psi=5.0), 0.5)
        runs.append(plant.state)
    assert np.array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_suspension_roll_settles_on_the_lean_target_and_level_without_one():
    plant = BicyclePlant(P, roll_model="suspension")
    plant.reset(np.array([0, 0, 0, 0, 0, 0, 1.0, 0]))
    _drive(plant, LowLevelCommand(lean_target=-0.15), 2.0)
    assert plant.state[THETA] == pytest.approx(-0.15, abs=1e-4)
    _drive(plant, LowLevelCommand(lean_target=0.0, m_theta=15.0), 2.0)
    assert plant.state[THETA] == pytest.approx(0.0, abs=1e-4)  # M_theta does not move the legs' roll


def test_paper_roll_model_swings_about_theta_star_when_unactuated():
    plant = BicyclePlant(P, roll_model="paper")
    plant.reset(np.array([0, 0, 0, 0, 0, 0, 1.5, 0]))
    thetas = []
    for _ in range(2600):  # a steady turn (constant M_psi), M_theta = 0
        plant.step(LowLevelCommand(m_psi=30.0), P.plant.dt)
        thetas.append(plant.state[THETA])
    theta_star = -math.atan(1.5 * plant.state[PSI_DOT] / 9.81)
    period = 2 * math.pi / math.sqrt(15 * 9.81 * 0.4 / 2.5)
    assert min(thetas) == pytest.approx(2 * theta_star, rel=0.1)  # undamped: swings to 2 theta*
    assert max(thetas[200:]) > 0.8 * theta_star  # ... and back towards 0
    one_period = thetas[-int(round(period / P.plant.dt)):]
    assert np.mean(one_period) == pytest.approx(theta_star, rel=0.05)


def test_lift_off_and_rollover_events():
    plant = BicyclePlant(P, roll_model="paper")
    # a hard turn at speed with the body leaning the wrong way: |LTR| > 1
    plant.reset(np.array([0, 0, 0, 2.0, 0.6, 0, 3.0, 0]))
    _drive(plant, LowLevelCommand(m_psi=200.0, m_theta=15.0), 0.5)
    kinds = [e.kind for e in plant.pop_events()]
    assert "lift_off" in kinds and "rollover" in kinds
    assert plant.rolled_over
    assert plant.pop_events() == []


def test_standing_start_is_finite():
    plant = BicyclePlant(P)
    plant.reset(np.zeros(8))
    _drive(plant, LowLevelCommand(a_x=1.0, m_psi=1.0), 1.0)
    assert np.all(np.isfinite(plant.state))
    assert plant.state[V] > 0.9


def test_unknown_plant_and_roll_model():
    with pytest.raises(ValueError, match="unknown plant 'tank'"):
        make_plant("tank", P)
    with pytest.raises(ValueError, match="unknown roll model"):
        BicyclePlant(P, roll_model="rigid")


def test_theta_dot_is_damped_in_suspension_mode():
    plant = BicyclePlant(P)
    plant.reset(np.array([0, 0, 0, 0, 0.2, 0, 1.0, 0]))
    _drive(plant, LowLevelCommand(), 3.0)
    assert abs(plant.state[THETA_DOT]) < 1e-4
