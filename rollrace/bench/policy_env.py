"""Training env speed (controller.rl.env): policy steps per second of all envs with random actions.

Variants, all at the paper's 50 Hz policy: the MuJoCo plant's physics (0.002 s, decimation 10:
the firmware's 500 Hz PD, Euler, elliptic cones: what the robot runs and what judges a policy);
Isaac Lab's locomotion rates, which the paper trains in (0.005 s, 4: a 200 Hz PD, taken
implicitly with "implicitfast"); and those with pyramidal friction cones (a cheaper contact
solve; PhysX's friction is not an elliptic cone either). The last is the physics that
`rollrace policy train finetune` trains in (controller/rl/configs/finetune.toml): the goal
applies to it (`trains_here`), and its policies are judged on the plant.
The baseline, measured in the same run, is bare MuJoCo: one robot of the variant rolling
straight on its stance, stepped in a Python loop (the physics at its cheapest, one core);
`vs_bare_physics` is the env's physics-step rate over it. Random actions make the contact solve
2-4x dearer than steady rolling (more Newton iterations), so the ratio stays below the thread
count. On a shared machine the rates depend on the CPU share the run got: `cpu_cores_used`, and
`policy_steps_per_cpu_s` (per core-second).
"""

from __future__ import annotations

import os
import time
from dataclasses import replace

import mujoco
import numpy as np

from controller.params import Params
from controller.rl.env import Go2WTrainEnv
from controller.rl.env_config import EnvConfig

GOAL_POLICY_STEPS_PER_S = 5000.0
# (physics_dt, decimation, integrator, cone); "" = the model's (Euler, elliptic: the MuJoCo plant's)
VARIANTS = ((0.002, 10, "", ""), (0.005, 4, "implicitfast", ""), (0.005, 4, "implicitfast", "pyramidal"))
ACTION_RANGE = 0.5  # random actions uniform in +-this (legs +-0.125 rad, wheels +-5 rad/s by default_spec)
# "random": uniform around the stance with the wheels' targets around 0, so robots started
# moving brake hard and many fall (heavy contact physics, many resets: an untrained policy);
# "rolling": the same noise around wheels rolling at each robot's speed (a policy that drives).
MODES = ("random", "rolling")


def _training_physics() -> tuple:
    """(physics_dt, decimation, integrator, cone) of the fine-tune config: the physics trained in."""
    from controller.rl.train_config import resolve_train_config

    e = resolve_train_config("finetune").env
    return e.physics_dt, e.decimation, e.integrator, e.cone


def _actions(env: Go2WTrainEnv, rng: np.random.Generator, mode: str) -> np.ndarray:
    a = rng.uniform(-ACTION_RANGE, ACTION_RANGE, (env.num_envs, 16))
    if mode == "rolling":
        g, s = env.robot.geometry, env.spec
        wheel_sdk = s.sdk_of_joint[s.wheel_slots] - 12
        speed = env.meas.z[:, 6:7] / g.wheel_radius * np.asarray(g.wheel_sign)[wheel_sdk]
        a[:, s.wheel_slots] += speed / s.action.wheel_scale
    return a


def _bare_physics(cfg: EnvConfig, params: Params, seconds: float) -> float:
    """Physics steps/s of one robot of this variant rolling straight at 1 m/s on its stance, stepped
    alone in a Python loop (mj_step): the cheapest this physics gets, one core."""
    env = Go2WTrainEnv(replace(cfg, num_envs=1, threads=1, randomize=False, obs_noise=False, impulse_s=0.0,
                               init_speed=(1.0, 1.0)), params)
    try:
        g, s = env.robot.geometry, env.spec
        a = np.zeros((1, 16))
        rolling = np.asarray(g.wheel_sign) / g.wheel_radius  # 1 m/s [rad/s], SDK wheel order
        a[0, s.wheel_slots] = rolling[s.sdk_of_joint[s.wheel_slots] - 12] / s.action.wheel_scale
        for _ in range(10):
            env.step(a)
        m, d = env.models[0], mujoco.MjData(env.models[0])
        mujoco.mj_setState(m, d, env.state[0], mujoco.mjtState.mjSTATE_FULLPHYSICS.value)
        d.ctrl[:] = env._control[0, 0, :m.nu]
    finally:
        env.close()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(100):
            mujoco.mj_step(m, d)
        n += 100
    return n / (time.perf_counter() - t0)


def bench_env(num_envs: int = 256, seconds: float = 10.0, threads: int = 0, params: Params = Params(),
              config: EnvConfig = EnvConfig(), seed: int = 0) -> dict:
    """{"<variant>_<mode>": {policy_steps_per_s, physics_steps_per_s, ...}} for VARIANTS x MODES,
    `seconds` each."""
    out: dict = {"num_envs": num_envs, "threads": threads or os.cpu_count(), "cpus": os.cpu_count(),
                 "goal_policy_steps_per_s": GOAL_POLICY_STEPS_PER_S}
    rng = np.random.default_rng(seed)
    trained_in = _training_physics()
    for (dt, dec, integrator, cone), mode in ((v, m) for v in VARIANTS for m in MODES):
        cfg = replace(config, num_envs=num_envs, physics_dt=dt, decimation=dec, integrator=integrator, cone=cone,
                      threads=threads, seed=seed)
        env = Go2WTrainEnv(cfg, params)
        try:
            env.step(_actions(env, rng, mode))  # warm up the thread pool
            steps = resets = 0
            cpu0, t0 = time.process_time(), time.perf_counter()
            while time.perf_counter() - t0 < seconds:
                _, _, done, _ = env.step(_actions(env, rng, mode))
                steps += 1
                resets += int(done.sum())
            wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        finally:
            env.close()
        bare = _bare_physics(cfg, params, min(2.0, seconds / 4))
        rate = steps * num_envs / wall
        out[f"dt{dt:g}_dec{dec}{'_' + cone if cone else ''}_{mode}"] = {
            "physics_dt": dt, "decimation": dec, "integrator": integrator or "model's", "cone": cone or "model's",
            "policy_steps_per_s": rate, "physics_steps_per_s": rate * dec,
            "policy_steps_per_cpu_s": steps * num_envs / cpu,  # per core-second this process got
            "bare_physics_steps_per_s": bare, "vs_bare_physics": rate * dec / bare, "cpu_cores_used": cpu / wall,
            "resets_per_s": resets / wall, "meets_goal": rate >= GOAL_POLICY_STEPS_PER_S,
            "trains_here": (dt, dec, integrator, cone) == trained_in}
    return out
