"""Closed-loop DAgger (controller/rl/loop_dagger.py): the mixed low level, the fit, the export."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from controller.params import Params, ParamsError
from controller.policy.observation import OBS_SLICES
from controller.policy.spec import default_spec
from controller.rl.loop_dagger import (
    LoopDaggerConfig, MixedLowLevel, NormalizedActor, export_loop_policy, fit, noise_vector,
)
from controller.rl.teacher import teacher_action


def test_beta_starts_with_the_teacher_alone_and_ends_with_the_policy_alone():
    cfg = LoopDaggerConfig(iterations=4, beta_start=0.6, beta_decay=0.5)
    assert [cfg.beta(k) for k in range(5)] == [1.0, 0.6, 0.3, 0.15, 0.0]
    with pytest.raises(ParamsError, match="iterations >= 1"):
        LoopDaggerConfig(iterations=0)
    with pytest.raises(ParamsError, match=r"\[0, 1\]"):
        LoopDaggerConfig(beta_start=1.5)
    with pytest.raises(ParamsError, match="starts must be some of flying, standing, got rolling"):
        LoopDaggerConfig(starts=("flying", "rolling"))


def test_the_folded_network_is_the_normalized_one():
    params = Params()
    mlp = torch.nn.Sequential(torch.nn.Linear(53, 8), torch.nn.ELU(), torch.nn.Linear(8, 16))
    rng = np.random.default_rng(0)
    actor = NormalizedActor(mlp, rng.normal(size=53), rng.uniform(0.1, 3.0, size=53))
    x = torch.as_tensor(rng.normal(size=(5, 53)), dtype=torch.float32)
    with torch.no_grad():
        assert torch.allclose(actor(x), actor.folded()(x), atol=1e-4)
    assert noise_vector(default_spec(params), params)[OBS_SLICES["command"]].tolist() == [0.0, 0.0, 0.0]


def test_the_fit_cannot_copy_the_previous_action():
    """Labels equal to the observed previous action: a fit that sees a_{t-1} copies it; with the
    column shuffled (the default) it cannot, which is the point (copycat guard)."""
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(2000, 53))
    labels = obs[:, OBS_SLICES["last_action"]].copy()
    cfg = LoopDaggerConfig(epochs=30, lr=3e-3)
    params = replace(Params(), rl=replace(Params().rl, network=replace(Params().rl.network, hidden=(64,))))
    mse = {}
    for decorrelate in (False, True):
        actor = fit(obs, labels, params, replace(cfg, decorrelate_last_action=decorrelate), log=lambda _: None)
        with torch.no_grad():
            pred = actor(torch.as_tensor(obs, dtype=torch.float32)).numpy()
        mse[decorrelate] = float(np.mean((pred - labels) ** 2))
    assert mse[False] < 0.1 and mse[True] > 0.8, mse


def test_the_mixed_low_level_labels_with_the_teacher_and_executes_by_beta(tmp_path):
    from controller.lowlevel.command import LowLevelCommand
    from controller.lowlevel.model_based import ModelBasedLowLevel
    from controller.plants.mujoco_go2w import MujocoGo2WPlant

    params = Params()
    spec = default_spec(params)
    plant = MujocoGo2WPlant(params)
    z0 = np.zeros(8)
    z0[6] = 1.0
    plant.reset(z0)
    cmd = LowLevelCommand(a_x=0.5, m_psi=2.0, m_theta=0.0, v_target=1.05, psi_dot_target=0.1)
    student_action = np.full(16, 0.3)

    def run(beta):
        teacher = ModelBasedLowLevel(params, plant.geometry, plant.tau_max)
        shadow = ModelBasedLowLevel(params, plant.geometry, plant.tau_max)
        m = MixedLowLevel(teacher, lambda obs: student_action, spec, beta, np.random.default_rng(0), None)
        targets = m.update(cmd, plant)
        return m, targets, shadow.update(cmd, plant)

    m, targets, expected = run(1.0)
    np.testing.assert_allclose(m.labels[0], teacher_action(expected, spec))
    np.testing.assert_allclose(targets.q_des, expected.q_des, atol=1e-9)
    np.testing.assert_allclose(targets.qd_des, expected.qd_des, atol=1e-9)
    np.testing.assert_allclose(m.last_action, m.labels[0])
    m, targets, expected = run(0.0)
    np.testing.assert_allclose(m.last_action, student_action)  # the student's action is executed ...
    np.testing.assert_allclose(m.labels[0], teacher_action(expected, spec))  # ... the teacher's is the label
    assert not np.allclose(targets.q_des, expected.q_des)
    # the exported file is the runner's: a plain MLP with the spec beside it
    from controller.policy.files import load_policy

    actor = NormalizedActor(torch.nn.Sequential(torch.nn.Linear(53, 4), torch.nn.ELU(), torch.nn.Linear(4, 16)),
                            np.zeros(53), np.ones(53))
    path = export_loop_policy(actor, spec, tmp_path / "p.onnx")
    obs = np.random.default_rng(2).normal(size=53)
    with torch.no_grad():
        want = actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy()
    np.testing.assert_allclose(load_policy(path).act(obs), want, atol=1e-5)


def test_one_round_on_real_mpc_laps(l_track, l_raceline, tmp_path):
    """Round 0 drives the teacher's own laps (roll ON and OFF) and labels every 50 Hz step; round 1
    runs the fitted policy alone (beta 0) and its states are labelled too."""
    from controller.rl.loop_dagger import loop_dagger, plot_rounds

    params = Params()
    seen = []
    cfg = LoopDaggerConfig(iterations=1, laps=1, v_max=(params.mpc.bounds.v_max,), starts=("flying",), epochs=5)
    actor, rounds = loop_dagger(l_track, lambda v: l_raceline, params, default_spec(params), cfg,
                                log=lambda _: None, on_round=lambda k, a, r: seen.append(k))
    assert seen == [0, 1] and [r.beta for r in rounds] == [1.0, 0.0]
    teacher = rounds[0]
    assert [(r["roll"], r["status"], r["laps"]) for r in teacher.runs] == [(True, "completed", 1), (False, "completed", 1)]
    # one sample per 50 Hz step of two ~8.5 s laps
    assert 700 < teacher.samples < 1100, teacher.samples
    assert rounds[1].samples > 0 and all(np.isfinite(r.fit_mse) for r in rounds)
    assert plot_rounds(rounds, tmp_path / "curve.png").stat().st_size > 10_000
