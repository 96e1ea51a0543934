"""The batched MuJoCo training env: its robot is the plant's, resets, steps, terminations, time
outs, randomization, commands, the teacher hooks, and one rsl-rl PPO iteration on it."""

import dataclasses
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from controller.lowlevel.model_based import ModelBasedLowLevel
from controller.params import Params, ParamsError
from controller.plants.mujoco_go2w import MujocoGo2WPlant
from controller.rl import commands as cmds
from controller.policy.action import action_to_joint, targets_from_action
from controller.rl.env import Go2WTrainEnv
from controller.rl.env_model import STATE_FULL
from controller.rl.env_config import EnvConfig, command_ranges, env_config_from_dict, load_env_config
from controller.rl.events import EVENT_TERMS, friction_coefficient, sample_events, table_rows
from controller.policy.observation import OBS_SLICES, build_observation
from controller.policy.spec import default_spec
from controller.robot.legs import JointTargets

P = Params()
QUIET = EnvConfig(num_envs=4, randomize=False, obs_noise=False, impulse_s=0.0, init_speed=(1.0, 1.0), threads=1)


def cruise(env, speed=1.0):
    """Actions holding the stance with the wheels rolling at `speed`."""
    g = env.robot.geometry
    qd = np.r_[np.zeros(12), np.asarray(g.wheel_sign) * speed / g.wheel_radius]
    t = JointTargets(q_des=np.tile(P.go2w.stance, 4), qd_des=qd, kp=np.zeros(16), kd=np.zeros(16))
    return env.actions_from_targets([t] * env.num_envs)


@pytest.fixture(scope="module")
def quiet_env():
    env = Go2WTrainEnv(QUIET)
    yield env
    env.close()


def test_the_envs_robot_and_pd_are_the_mujoco_plants(quiet_env):
    env, plant = quiet_env, MujocoGo2WPlant(P)
    m, pm = env.robot.model, plant.model
    tires = env.robot.tire_geoms
    for field in ("geom_friction", "geom_solimp", "geom_solref", "geom_priority", "geom_condim"):
        assert np.array_equal(getattr(m, field)[tires], getattr(pm, field)[tires]), field
    assert np.array_equal(m.body_mass, pm.body_mass) and m.opt.timestep == pm.opt.timestep
    assert np.array_equal(env.robot.tau_max, plant.tau_max)
    env.reset([0])
    mujoco.mj_setState(pm, plant.data, env.state[0], STATE_FULL)
    mujoco.mj_forward(pm, plant.data)
    spec, rng = default_spec(P), np.random.default_rng(0)
    for _ in range(15):  # 0.3 s of random targets, the wheels driving
        a = np.r_[rng.uniform(-0.4, 0.4, 12), rng.uniform(0.8, 1.6, 4) * np.asarray(env.robot.geometry.wheel_sign)]
        t = targets_from_action(a, spec)
        env.step(np.tile(a, (env.num_envs, 1)))
        plant.step(t, env.dt)
    # the same physics step by step: the MuJoCo PD actuators are the plant's Python PD
    assert np.abs(env.state[0, 1:1 + pm.nq] - plant.data.qpos).max() < 1e-7
    assert np.abs(plant.data.qvel).max() > 1.0  # it moved


def test_reset_and_step_shapes_and_info(quiet_env):
    env = quiet_env
    obs = env.reset()
    assert set(obs) == {"policy", "critic"} and obs["policy"].shape == (4, 53)
    obs, rew, done, info = env.step(cruise(env))
    assert rew.shape == (4,) and done.shape == (4,) and done.dtype == bool
    assert set(info["rewards"]) == {f.name for f in dataclasses.fields(P.rl.rewards)}
    assert info["delivered"].shape == (4, 3) and info["time_outs"].shape == (4,)
    assert np.all(np.isfinite(rew)) and not done.any()
    # the observation is the runner's: build_observation of the measured state
    m = env.meas
    want = build_observation(m.lin_vel_b, m.ang_vel_b, env.command, m.q, m.qd, env.action, env.spec)
    assert np.array_equal(obs["critic"], want) and np.array_equal(obs["policy"], want)  # no noise here
    assert np.allclose(obs["policy"][:, OBS_SLICES["lin_vel"]][:, 0], 1.0, atol=0.3)  # driving forward ~1 m/s


def test_same_seed_same_episode_other_seed_another():
    cfg = dataclasses.replace(QUIET, num_envs=3, randomize=True, obs_noise=True, init_speed=None, seed=5)
    runs = []
    for seed in (5, 5, 6):
        env = Go2WTrainEnv(dataclasses.replace(cfg, seed=seed))
        rng = np.random.default_rng(0)
        out = [env.step(rng.uniform(-0.3, 0.3, (3, 16)))[:2] for _ in range(5)]
        runs.append((np.concatenate([o["policy"] for o, _ in out]), np.concatenate([r for _, r in out])))
        env.close()
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    assert not np.allclose(runs[0][0], runs[2][0])


def test_a_rolled_over_robot_terminates_and_restarts(quiet_env):
    env = quiet_env
    env.reset()
    b = 1 + env.robot.base_q
    env.state[2, b + 3:b + 7] = (math.cos(0.6), math.sin(0.6), 0.0, 0.0)  # rolled 1.2 rad
    env.episode_step[:] = 7
    _, rew, done, info = env.step(cruise(env))
    assert done[2] and info["terminated"][2] and not info["time_outs"][2]
    assert not done[[0, 1, 3]].any()
    assert env.episode_step[2] == 0 and env.episode_step[0] == 8  # env 2 restarted, the others go on
    assert abs(env.meas.roll[2]) < 0.01


def test_a_diverged_simulation_ends_its_episode_with_a_finite_reward(quiet_env):
    env = quiet_env
    env.reset()
    dv = 1 + env.robot.model.nq + env.robot.base_v
    env.state[3, dv + 3:dv + 6] = 1e5  # spun up beyond any physics
    obs, rew, done, info = env.step(cruise(env))
    assert done[3] and info["terminated"][3] and np.all(np.isfinite(rew)) and np.all(np.isfinite(obs["policy"]))
    assert not done[:3].any() and env.episode_step[3] == 0


def test_a_trunk_on_the_floor_is_a_non_foot_contact():
    env = Go2WTrainEnv(dataclasses.replace(QUIET, num_envs=2))
    env.state[1, 1 + env.robot.base_q + 2] = 0.03  # trunk box (half height 0.057) into the floor
    _, rew, done, info = env.step(cruise(env))
    assert info["non_foot_contacts"][1] >= 1 and info["terminated"][1]
    assert info["rewards"]["non_foot_contact"][1] <= -12.0 * env.dt and info["rewards"]["non_foot_contact"][0] == 0
    env.close()


def test_episodes_time_out_at_episode_end():
    env = Go2WTrainEnv(dataclasses.replace(QUIET, episode_s=0.1))  # 5 policy steps
    assert env.max_episode_steps == 5
    for k in range(5):
        _, _, done, info = env.step(cruise(env))
        assert done.all() == (k == 4) and info["time_outs"].all() == (k == 4)
    assert not info["terminated"].any() and np.all(env.episode_step == 0)
    env.close()


def test_randomization_changes_each_model_within_the_table():
    table = P.rl.randomization
    env = Go2WTrainEnv(dataclasses.replace(QUIET, num_envs=6, randomize=True, seed=3))
    d, r = env.defaults, env.robot
    masses = np.array([m.body_mass for m in env.models])
    off = masses[:, d.trunk] - d.body_mass[d.trunk]
    assert np.all((off >= table.base_mass_offset_kg[0]) & (off <= table.base_mass_offset_kg[1]))
    scale = masses[:, d.others] / d.body_mass[d.others]
    assert np.all((scale >= table.other_mass_scale[0]) & (scale <= table.other_mass_scale[1]))
    mu = np.array([m.geom_friction[r.tire_geoms[0], 0] for m in env.models])
    assert np.all((mu >= table.dynamic_friction[0]) & (mu <= min(table.dynamic_friction[1], table.static_friction[1])))
    com = np.array([m.body_ipos[d.trunk] for m in env.models]) - d.body_ipos[d.trunk]
    assert np.all(np.abs(com) <= table.com_offset_m[1])
    legs = env.kp[:, :12] / env.kp0[:12]
    assert np.all((legs >= table.stiffness_scale[0]) & (legs <= table.stiffness_scale[1]))
    assert np.all((env.kd / env.kd0 >= table.damping_scale[0]) & (env.kd / env.kd0 <= table.damping_scale[1]))
    assert len({round(float(x), 9) for x in off}) == 6  # each env its own draw
    # the gains reach the PD actuators
    m0 = env.models[0]
    assert np.allclose(m0.actuator_biasprm[r.act[:12], 1], -env.kp[0, :12])
    assert np.allclose(m0.actuator_gainprm[r.act[12:], 0], env.kd[0, 12:])
    env.close()


def test_event_terms_cover_the_table_and_sample_inside_it():
    assert sorted(t.name for t in EVENT_TERMS) == sorted(table_rows())
    table = P.rl.randomization
    s = sample_events(np.random.default_rng(1), 500, table, "reset", 16)
    for name, x in s.items():
        lo, hi = getattr(table, name)
        assert x.min() >= lo and x.max() <= hi and x.max() - x.min() > 0.5 * (hi - lo), name
    again = sample_events(np.random.default_rng(1), 500, table, "reset", 16)
    assert all(np.array_equal(s[k], again[k]) for k in s)
    assert friction_coefficient(0.5, 0.7) == 0.5 and friction_coefficient(0.9, 0.4) == 0.4


def test_observation_noise_is_the_tables_and_only_the_actors():
    env = Go2WTrainEnv(dataclasses.replace(QUIET, obs_noise=True))
    obs, *_ = env.step(cruise(env))
    diff = obs["policy"] - obs["critic"]
    n, s = P.rl.obs_noise, env.spec.observation
    for name, bound in (("lin_vel", n.lin_vel * s.lin_vel), ("ang_vel", n.ang_vel * s.ang_vel),
                        ("joint_vel", n.joint_vel * s.joint_vel), ("joint_pos", n.joint_pos * s.joint_pos)):
        d = np.abs(diff[:, OBS_SLICES[name]])
        assert d.max() <= bound + 1e-12 and d.max() > 0.3 * bound, name
    assert np.array_equal(diff[:, OBS_SLICES["command"]], 0 * diff[:, OBS_SLICES["command"]])
    env.close()


def test_commands_stay_in_the_ranges_and_are_held():
    env = Go2WTrainEnv(dataclasses.replace(QUIET, num_envs=8, resample_s=(0.1, 0.1), init_speed=(1.0, 1.0)))
    lo, hi = command_ranges(env.config, P).T
    seen = []
    for _ in range(10):
        _, _, _, info = env.step(cruise(env))
        seen.append(info["command"])
    seen = np.array(seen)
    assert np.all(seen >= lo) and np.all(seen <= hi)
    assert np.array_equal(seen[0], seen[4]) and not np.allclose(seen[4], seen[5])  # held 5 steps, then new
    env.close()


def test_trace_commands_replay_the_recorded_mpc_commands(tmp_path):
    n = 100
    u = np.stack([np.linspace(-1, 1, n), np.linspace(0, 30, n), np.linspace(-5, 5, n)], 1)
    tr = cmds.Traces(u=u, v=np.full(n, 1.0), segment=np.r_[np.zeros(60, int), np.ones(40, int)], dt=0.02)
    cmds.save_traces(tr, tmp_path / "mpc_traces_test.npz")
    env = Go2WTrainEnv(dataclasses.replace(QUIET, trace_dir=str(tmp_path), trace_share=1.0, seed=2))
    got = [env.command.copy()]
    for _ in range(3):
        env.step(cruise(env))
        got.append(env.command.copy())
    rows = [[int(np.argmin(np.abs(u[:, 1] - g[1]))) for g in step] for step in got]
    for e in range(env.num_envs):  # consecutive samples of one run, wrapping within it
        idx = [r[e] for r in rows]
        seg = tr.segment[idx[0]]
        assert all(tr.segment[i] == seg for i in idx)
        start, length = (0, 60) if seg == 0 else (60, 40)
        assert [(i - start) % length for i in idx] == [((idx[0] - start) + k) % length for k in range(4)]
    assert np.allclose(np.array(got)[:, :, 1:], u[np.array(rows)][:, :, 1:])
    env.close()


def test_guard_keeps_the_speed_in_the_mpcs_bounds():
    u = np.array([[-1.0, 1, 1], [1.0, 1, 1], [-1.0, 1, 1], [1.0, 1, 1]])
    out = cmds.guard_a_x(u, np.array([0.1, 0.1, 3.5, 3.5]), 0.3, 3.0)
    assert list(out[:, 0]) == [0.0, 1.0, -1.0, 0.0] and np.array_equal(out[:, 1:], u[:, 1:])


def test_bad_trace_file_is_one_line(tmp_path):
    bad = tmp_path / "mpc_traces_bad.npz"
    bad.write_text("no")
    with pytest.raises(ParamsError, match="not a command trace file"):
        cmds.load_traces(bad)


def test_teacher_drives_the_env_through_plant_views(quiet_env):
    env = quiet_env
    env.reset()
    lls = [ModelBasedLowLevel(P, env.robot.geometry, env.robot.tau_max) for _ in range(env.num_envs)]
    for _ in range(10):
        cmd0 = env.teacher_command(0)
        targets = [ll.update(env.teacher_command(i), env.plant_view(i)) for i, ll in enumerate(lls)]
        a = env.actions_from_targets(targets)
        q_des, qd_des, _, _ = action_to_joint(a, env.spec)  # the inverse map is exact inside the clip
        assert np.allclose(q_des, [t.q_des for t in targets]) and np.allclose(qd_des, [t.qd_des for t in targets])
        _, _, done, _ = env.step_targets(targets)
        assert not done.any()
    assert cmd0.a_x == env.command[0, 0] and cmd0.v_target == pytest.approx(env.meas.z[0, 6], abs=0.3)
    view = env.plant_view(1)
    q, qd = view.joint_state()
    assert view.state.shape == (8,) and q.shape == qd.shape == (16,) and np.array_equal(q, env.meas.q[1])


def test_env_config_reads_toml_and_refuses_unknown_keys(tmp_path):
    f = tmp_path / "env.toml"
    f.write_text("[env]\nnum_envs = 12\nphysics_dt = 0.005\ndecimation = 4\nm_psi_range = [-20, 20]\n")
    cfg = load_env_config(f)
    assert (cfg.num_envs, cfg.policy_dt, cfg.m_psi_range) == (12, 0.02, (-20.0, 20.0))
    assert cfg.a_x_range is None and command_ranges(cfg, P)[0].tolist() == [P.mpc.bounds.a_x_min, P.mpc.bounds.a_x_max]
    with pytest.raises(ParamsError, match="unknown env config key 'env.num_env'"):
        env_config_from_dict({"num_env": 3})
    with pytest.raises(ParamsError, match="must be a list of 2"):
        env_config_from_dict({"a_x_range": [1.0]})
    with pytest.raises(ParamsError, match="decimation must be at least 1"):
        env_config_from_dict({"decimation": 0})
    with pytest.raises(ParamsError, match="env.integrator must be one of"):
        env_config_from_dict({"integrator": "verlet"})
    with pytest.raises(ParamsError, match="env.cone must be one of"):
        env_config_from_dict({"cone": "round"})


def test_the_coarse_rate_variant_runs_implicit():
    env = Go2WTrainEnv(dataclasses.replace(QUIET, physics_dt=0.005, decimation=4, integrator="implicitfast",
                                           cone="pyramidal"))
    m = env.models[0]
    assert m.opt.timestep == 0.005 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and QUIET.cone == ""  # the plant's cone by default
    assert env.dt == pytest.approx(0.02) and env.max_episode_steps == 1000
    for _ in range(5):
        _, _, done, _ = env.step(cruise(env))
    assert not done.any() and np.all(np.abs(env.meas.z[:, 6] - 1.0) < 0.3)
    env.close()


def test_rsl_rl_runs_one_ppo_iteration_on_the_env(tmp_path):
    torch = pytest.importorskip("torch")
    from rsl_rl.runners import OnPolicyRunner

    from controller.rl.vecenv import RslVecEnv

    venv = RslVecEnv(Go2WTrainEnv(dataclasses.replace(QUIET, num_envs=8, obs_noise=True)))
    train_cfg = {
        "num_steps_per_env": 4, "max_iterations": 1, "save_interval": 10, "logger": "tensorboard",
        "obs_groups": {"actor": ["actor"], "critic": ["critic"]}, "check_for_nan": True,
        "algorithm": {"class_name": "PPO", "num_learning_epochs": 1, "num_mini_batches": 2, "clip_param": 0.2,
                      "gamma": 0.99, "lam": 0.95, "value_loss_coef": 1.0, "entropy_coef": 0.0, "learning_rate": 1e-3,
                      "max_grad_norm": 1.0, "use_clipped_value_loss": True, "schedule": "fixed", "desired_kl": 0.01},
        "actor": {"class_name": "MLPModel", "hidden_dims": [16], "activation": "elu", "obs_normalization": False,
                  "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": 0.5, "std_type": "scalar"}},
        "critic": {"class_name": "MLPModel", "hidden_dims": [16], "activation": "elu", "obs_normalization": False},
    }
    torch.manual_seed(0)
    runner = OnPolicyRunner(venv, train_cfg, log_dir=str(tmp_path), device="cpu")
    before = [p.detach().clone() for p in runner.alg.actor.parameters()]
    runner.learn(num_learning_iterations=1)
    after = list(runner.alg.actor.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before))  # PPO updated the actor
    obs = venv.get_observations()
    assert set(obs.keys()) == {"policy", "actor", "critic"} and obs["actor"].shape == (8, 53)
    _, _, dones, extras = venv.step(torch.zeros(8, 16))
    assert extras["time_outs"].dtype == torch.bool and "Reward/a_x_tracking" in extras["log"]
    venv.episode_length_buf = torch.full((8,), 3)
    assert np.all(venv.env.episode_step == 3)
    venv.close()


def test_mpc_traces_are_recorded_once_and_cover_the_mpcs_envelope(tmp_path):
    path = cmds.record_mpc_traces(tmp_path, P, laps=1)
    tr = cmds.load_traces(path)
    on, off = tr.segment == 0, tr.segment == 1
    assert on.sum() > 200 and off.sum() > 200 and tr.dt == pytest.approx(1 / P.rates.policy_hz)
    b = P.mpc.bounds
    assert tr.u[:, 0].min() >= b.a_x_min - 1e-6 and tr.u[:, 0].max() <= b.a_x_max + 1e-6
    assert np.abs(tr.u[off, 2]).max() < 1e-9 and np.abs(tr.u[on, 2]).max() > 1.0  # roll OFF never leans
    assert np.abs(tr.u[:, 1]).max() > 1.0 and tr.v.max() > 1.0
    stamp = path.stat().st_mtime_ns
    assert cmds.record_mpc_traces(tmp_path, P, laps=1) == path and path.stat().st_mtime_ns == stamp  # cached
    assert cmds.find_traces(tmp_path) == path


UNITREE = Path(__file__).resolve().parents[2] / "shared" / "models" / "unitree_go2w" / "scene_flat.xml"


@pytest.mark.skipif(not UNITREE.is_file(), reason=f"missing {UNITREE} (the reference copy of Unitree's Go2-W model)")
def test_the_env_runs_unitrees_model_too():
    env = Go2WTrainEnv(dataclasses.replace(QUIET, num_envs=2, model_path=str(UNITREE)))
    assert len(env.robot.tire_geoms) == 8 and len(env.robot.body_sensor) == 13  # two tire meshes per wheel
    for _ in range(10):
        _, rew, done, info = env.step(cruise(env))
    assert not done.any() and np.all(np.isfinite(rew)) and np.all(env.meas.z[:, 6] > 0.5)
    env.close()
