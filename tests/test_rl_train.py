"""Training the RL low level: config, teacher, a tiny run with resume and export, identification."""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controller.params import Params, ParamsError
from controller.policy.action import action_to_joint
from controller.rl.evaluate import step_sequence
from controller.sysid.delivery import fit_delay_gain
from controller.policy.spec import default_spec, permuted_spec
from controller.rl.teacher import action_from_targets, teacher_action
from controller.rl.train_config import (
    TrainConfig, dump_train_config, load_train_config, rsl_rl_cfg, train_config_from_dict,
)
from controller.robot.go2w_model import ACTUATOR_NAMES
from controller.robot.legs import N_LEG, JointTargets


# --------------------------------------------------------------------------- config


def test_default_config_round_trips_and_takes_the_papers_network(tmp_path):
    cfg = TrainConfig()
    assert load_train_config(dump_train_config(cfg, tmp_path / "t.toml")) == cfg
    net = Params().rl.network
    d = rsl_rl_cfg(cfg)
    assert d["actor"]["hidden_dims"] == list(net.hidden) == d["critic"]["hidden_dims"]
    assert d["actor"]["activation"] == net.activation
    assert (d["algorithm"]["gamma"], d["algorithm"]["lam"], d["algorithm"]["clip_param"]) == (0.99, 0.95, 0.2)


@pytest.mark.parametrize("data, words", [
    ({"ppo": {"max_iteration": 3}}, "unknown train config key 'ppo.max_iteration'"),
    ({"bcc": {}}, "unknown train config key 'bcc'"),
    ({"env": {"num_env": 3}}, "unknown env config key 'env.num_env'"),
    ({"bc": {"lr": -1.0}}, "'bc.lr' must be positive"),
    ({"bc": {"beta_start": 1.5}}, "'bc.beta_start' must be in [0, 1]"),
    ({"ppo": {"gamma": 1.2}}, "'ppo.gamma' must be in [0, 1]"),
    ({"ppo": {"actor_hidden": [64, 0]}}, "'ppo.actor_hidden' must be a non-empty list of positive integers"),
    ({"ppo": {"activation": "elux"}}, "'ppo.activation' 'elux' is not one of"),
    ({"ppo": {"num_steps_per_env": 2.5}}, "'ppo.num_steps_per_env' must be an integer"),
    ({"device": "tpu"}, "'device' must be 'cpu' or 'cuda'"),
    ({"seed": "one"}, "'seed' must be a number, got 'one'"),
])
def test_config_refuses_bad_keys_and_values_with_one_line(data, words):
    with pytest.raises(ParamsError) as err:
        train_config_from_dict(data)
    assert words in str(err.value)
    assert "\n" not in str(err.value)


def test_config_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[ppo]\nmax_iterations = [\n")
    with pytest.raises(ParamsError, match="bad.toml: not a readable TOML"):
        load_train_config(bad)
    with pytest.raises(ParamsError, match="not found"):
        load_train_config(tmp_path / "missing.toml")


# --------------------------------------------------------------------------- teacher


def _targets(rng) -> JointTargets:
    spec = default_spec(Params())
    _, _, kp, kd = action_to_joint(np.zeros(16), spec)
    q = np.tile(Params().go2w.stance, 4) + rng.uniform(-0.4, 0.4, N_LEG)
    qd = np.r_[np.zeros(N_LEG), rng.uniform(-30, 30, 4)]
    return JointTargets(q_des=q, qd_des=qd, kp=kp, kd=kd)


@pytest.mark.parametrize("permuted", [False, True])
def test_teacher_action_maps_back_to_the_teachers_targets(permuted):
    rng = np.random.default_rng(3)
    spec = default_spec(Params())
    if permuted:  # a policy whose joint order is not ours: wheels first, legs reversed
        spec = permuted_spec(spec, list(ACTUATOR_NAMES[N_LEG:]) + list(ACTUATOR_NAMES[:N_LEG][::-1]))
    for _ in range(5):
        t = _targets(rng)
        a = teacher_action(t, spec)
        q_des, qd_des, kp, kd = action_to_joint(a, spec)
        np.testing.assert_allclose(q_des, t.q_des, atol=1e-12)
        np.testing.assert_allclose(qd_des, t.qd_des, atol=1e-12)
        np.testing.assert_allclose(kd, t.kd)
    # batched, and clipped like the env clips: a target beyond the clip saturates
    ts = [_targets(rng) for _ in range(3)]
    a = action_from_targets(np.stack([t.q_des for t in ts]), np.stack([t.qd_des for t in ts]), spec)
    assert a.shape == (3, 16)
    far = JointTargets(q_des=ts[0].q_des, qd_des=np.r_[np.zeros(N_LEG), [500.0, 0, 0, 0]], kp=ts[0].kp, kd=ts[0].kd)
    assert np.max(np.abs(teacher_action(far, spec))) == spec.action.clip


def test_teacher_runs_the_model_based_low_level_on_the_env():
    from controller.rl.env import Go2WTrainEnv
    from controller.rl.env_config import EnvConfig
    from controller.rl.teacher import Teacher

    params = Params()
    spec = default_spec(params)
    env = Go2WTrainEnv(EnvConfig(num_envs=3, threads=1, randomize=False, obs_noise=False), params, spec)
    try:
        teacher = Teacher(env, params, spec)
        for _ in range(25):
            a = teacher.act()
            _, _, done, info = env.step(a)
            teacher.reset(np.flatnonzero(done))
        # the env ran the teacher's targets: what it took back is the last targets' action
        for i, t in enumerate(teacher.last_targets):
            q_des, qd_des, _, _ = action_to_joint(a[i], spec)
            np.testing.assert_allclose(q_des, t.q_des, atol=1e-9)
        assert not info["terminated"].any()  # the teacher holds the robots up
    finally:
        env.close()


# --------------------------------------------------------------------------- a tiny run


def _tiny(bc_iterations: int, ppo_iterations: int) -> TrainConfig:
    return train_config_from_dict({
        "seed": 1,
        "env": {"num_envs": 3, "threads": 1, "episode_s": 1.0},
        "bc": {"iterations": bc_iterations, "num_envs": 3, "steps_per_iteration": 8, "beta_decay_iterations": 2,
               "epochs": 2, "batch_size": 16, "save_interval": 1},
        "ppo": {"max_iterations": ppo_iterations, "num_steps_per_env": 8, "save_interval": 1,
                "actor_hidden": [16, 16], "critic_hidden": [16], "critic_warmup_iterations": 1,
                "num_mini_batches": 2, "num_learning_epochs": 2},
    })


def _rows(out: Path) -> list[tuple[str, int]]:
    with (out / "metrics.csv").open() as fh:
        return [(r["phase"], int(r["iteration"])) for r in csv.DictReader(fh)]


@pytest.mark.slow
def test_tiny_run_checkpoints_resumes_and_exports(tmp_path):
    from controller.policy.files import load_policy
    from controller.rl.actor import export_checkpoint
    from controller.rl.train import train

    out = tmp_path / "run"
    # 1 BC iteration, no PPO yet: bc.pt holds iteration 0
    train(_tiny(1, 0), out, progress=False)
    assert _rows(out) == [("bc", 0)]
    with pytest.raises(ParamsError, match="already holds a training run"):
        train(_tiny(1, 0), out, progress=False)
    with pytest.raises(ParamsError, match="differs from the run's train.toml in bc.epochs"):
        train(replace(_tiny(2, 1), bc=replace(_tiny(2, 1).bc, epochs=3)), out, resume=True, progress=False)
    # lengthened: BC continues at iteration 1 (not 0), then PPO iteration 0
    train(_tiny(2, 1), out, resume=True, progress=False)
    assert _rows(out) == [("bc", 0), ("bc", 1), ("ppo", 0)]
    assert (out / "ppo" / "model_0.pt").is_file()
    assert list((out / "ppo").glob("events.out.tfevents.*"))  # rsl-rl's tensorboard log
    # and PPO continues at iteration 1 from model_0.pt
    meta = train(_tiny(2, 2), out, resume=True, progress=False)
    assert _rows(out) == [("bc", 0), ("bc", 1), ("ppo", 0), ("ppo", 1)]
    assert (out / "ppo" / "model_1.pt").is_file()
    assert meta["env_steps"] == 2 * 3 * 8 + 2 * 3 * 8
    assert meta["bc"]["iterations"] == 2 and meta["ppo"]["iterations"] == 2
    assert (out / "curve.png").stat().st_size > 1000
    # the exported policy loads and acts; the checkpoint's export gives the same actions
    pol = load_policy(out / "policy.onnx")
    obs = np.random.default_rng(0).normal(size=(4, 53)).astype(np.float32)
    again = load_policy(export_checkpoint(out / "ppo" / "model_1.pt", tmp_path / "again.onnx"))
    np.testing.assert_allclose(pol.act(obs), again.act(obs), atol=1e-5)
    assert pol.act(obs).shape == (4, 16)
    with pytest.raises(ParamsError, match="not a torch checkpoint"):
        (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
        export_checkpoint(tmp_path / "junk.pt", tmp_path / "x.onnx")


def test_read_onnx_mlp_gives_back_the_exported_network_and_refuses_other_files(tmp_path):
    import torch

    from controller.policy.export import export_onnx, mlp_actor, read_onnx_mlp
    from controller.policy.files import load_policy

    spec = default_spec(Params())
    path = export_onnx(mlp_actor((24, 12), "tanh", seed=3), spec, tmp_path / "p.onnx")
    layers, activation = read_onnx_mlp(path)
    assert activation == "tanh" and [tuple(w.shape) for w, _ in layers] == [(24, 53), (12, 24), (16, 12)]
    obs = np.random.default_rng(1).normal(size=(5, 53)).astype(np.float32)
    x = torch.as_tensor(obs)
    for k, (w, b) in enumerate(layers):
        x = x @ w.T + b
        x = torch.tanh(x) if k < len(layers) - 1 else x
    np.testing.assert_allclose(x.numpy(), load_policy(path).act(obs), atol=1e-5)
    (tmp_path / "junk.onnx").write_bytes(b"not onnx at all")
    with pytest.raises(ParamsError, match="not an ONNX file"):
        read_onnx_mlp(tmp_path / "junk.onnx")


def test_finetune_config_starts_ppo_from_the_shipped_policys_weights(tmp_path):
    """init_policy: the PPO actor holds go2w_rl's weights (its actions are the ONNX file's), the
    actor has no normalizer of its own (the file's is folded in), and a short run trains on."""
    from controller.policy.files import load_policy, resolve_policy
    from controller.rl.actor import actor_from_policy, build_actor
    from controller.rl.train import make_env, raw_env, train
    from controller.rl.train_config import resolve_train_config, shipped_configs

    assert "finetune" in shipped_configs()
    cfg = resolve_train_config("finetune")
    assert cfg.init_policy == "go2w_rl" and cfg.bc.iterations == 0
    assert rsl_rl_cfg(cfg)["actor"]["obs_normalization"] is False
    assert rsl_rl_cfg(cfg)["critic"]["obs_normalization"] is cfg.ppo.obs_normalization
    spec = default_spec(Params())
    small = replace(cfg, env=replace(cfg.env, num_envs=2, threads=1, trace_share=0.0, trace_dir=""),
                    ppo=replace(cfg.ppo, max_iterations=1, num_steps_per_env=4, critic_warmup_iterations=1,
                                num_mini_batches=1, num_learning_epochs=1),
                    bc=replace(cfg.bc, score_steps=0))
    env = make_env(small, Params(), spec, 2)
    try:
        actor = build_actor(env.get_observations(), small, env.num_actions)
        actor.load_state_dict(actor_from_policy(small, env.get_observations(), env.num_actions, spec))
    finally:
        raw_env(env).close()
    import torch
    obs = np.random.default_rng(2).normal(size=(6, 53)).astype(np.float32)
    from tensordict import TensorDict
    with torch.no_grad():
        mine = actor(TensorDict({"policy": torch.as_tensor(obs), "critic": torch.as_tensor(obs)}, batch_size=[6]))
    np.testing.assert_allclose(mine.numpy(), load_policy(resolve_policy("go2w_rl")).act(obs), atol=1e-4)
    meta = train(small, tmp_path / "ft", progress=False)
    assert meta["ppo"]["iterations"] == 1 and meta["bc"]["iterations"] == 0
    assert load_policy(tmp_path / "ft" / "policy.onnx").act(obs).shape == (6, 16)


@pytest.mark.parametrize("data, words", [
    ({"init_policy": "go2w_rl"}, "set bc.iterations = 0"),  # the default config clones first
    ({"init_policy": "no_such_policy", "bc": {"iterations": 0}, "ppo": {"max_iterations": 0}}, "neither a shipped policy"),
])
def test_init_policy_refuses_what_it_cannot_start_from(tmp_path, data, words):
    from controller.rl.train import train

    with pytest.raises(ParamsError, match=words):
        train(train_config_from_dict(data), tmp_path / "r", progress=False)


def test_unknown_train_config_name_is_one_line():
    from controller.rl.train_config import resolve_train_config

    with pytest.raises(ParamsError, match="neither a shipped config .*finetune"):
        resolve_train_config("fine-tune")


# --------------------------------------------------------------------------- identification


def test_fit_recovers_a_known_delay_and_gain():
    dt, delay_steps, gain = 0.02, 6, 0.76
    rng = np.random.default_rng(0)
    pairs = []
    for amps in ([1.0, 2.0], [3.0, 1.5]):
        c = step_sequence(amps, 0.7, dt)
        d = np.r_[np.zeros(delay_steps), gain * c[:-delay_steps]] + rng.normal(0, 0.02, len(c))
        pairs.append((c, d))
    delay, g = fit_delay_gain(pairs, dt, max_delay_s=0.4)
    assert delay == pytest.approx(delay_steps * dt)
    assert g == pytest.approx(gain, abs=0.01)
    # no delay, over-delivery
    c = step_sequence([2.0], 1.0, dt)
    assert fit_delay_gain([(c, 1.05 * c)], dt, 0.4) == pytest.approx((0.0, 1.05))


# --------------------------------------------------------------------------- CLI


def test_policy_cli_refuses_bad_input_with_one_line(tmp_path):
    from typer.testing import CliRunner

    from rollrace.cli import app

    bad = tmp_path / "bad.toml"
    bad.write_text("[ppo]\nmax_iteration = 3\n")
    cases = [
        (["policy", "train", str(bad), "--out", str(tmp_path / "run")], "unknown train config key 'ppo.max_iteration'"),
        (["policy", "train", "default", "--out", str(tmp_path / "run"), "--device", "tpu"], "--device must be cpu or cuda"),
        (["policy", "train", "default", "--out", str(tmp_path / "none"), "--resume"], "nothing to resume"),
        (["policy", "export", str(tmp_path / "missing.pt"), "--out", str(tmp_path / "p.onnx")], "checkpoint not found"),
        (["policy", "export", str(bad), "--out", str(tmp_path / "p.txt")], "must name an .onnx file"),
        (["policy", "eval", str(tmp_path / "missing.onnx")], "neither a shipped policy"),
        (["policy", "eval", "go2w_rl", "--plant", "bicycle"], "joint-level simulator only"),
        (["policy", "eval", "go2w_rl", "--speeds", "1,x"], "--speeds must be numbers"),
    ]
    for args, words in cases:
        res = CliRunner().invoke(app, args)
        assert res.exit_code == 2, (args, res.output)
        lines = [ln for ln in res.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and words in lines[0], (args, res.output)
    for cmd in (["policy", "--help"], ["policy", "train", "--help"], ["policy", "export", "--help"],
                ["policy", "eval", "--help"], ["bench", "policy", "--help"]):
        res = CliRunner().invoke(app, cmd)
        assert res.exit_code == 0 and "Usage" in res.output, (cmd, res.output)
