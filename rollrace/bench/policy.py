"""RL low level speed: policy inference per 50 Hz step, the training env, the shipped training.

* Inference: the shipped policy (or, without one, a random actor of the paper's size exported
  to ONNX) on one observation, median and p99 over `calls` calls (goal <= 0.3 ms); beside it,
  in the same run on the same MuJoCo plant state, PolicyLowLevel.update (observation, network,
  action map) and the baseline ModelBasedLowLevel.update, with their ratio.
* Training env: policy steps/s of all envs with random actions (controller.rl bench_env, the
  plant's 500 Hz PD, Isaac Lab's 200 Hz rates, and those with pyramidal cones, the physics the
  fine-tuning trains in; goal >= 5000 for the physics trained in).
* The shipped training: wall time and env steps from its meta.json.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np

GOAL_INFERENCE_MS = 0.3


def _timed(fn, calls: int) -> np.ndarray:
    for _ in range(min(50, calls)):  # warm up caches and the runtime's allocator
        fn()
    out = np.empty(calls)
    for k in range(calls):
        t0 = time.perf_counter()
        fn()
        out[k] = time.perf_counter() - t0
    return out * 1e3


def _stats(ms: np.ndarray) -> dict:
    return {"median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)), "calls": int(ms.size)}


def _policy_file(tmp: Path) -> tuple[Path, bool]:
    """The shipped default policy, or a random paper-size actor exported to tmp."""
    from controller.params import Params, ParamsError
    from controller.policy.files import resolve_policy

    try:
        return resolve_policy(""), True
    except ParamsError:
        from controller.policy.export import export_onnx, mlp_actor
        from controller.policy.spec import default_spec

        net = Params().rl.network
        return export_onnx(mlp_actor(net.hidden, net.activation), default_spec(Params()), tmp / "random.onnx"), False


def bench_inference(calls: int = 2000) -> dict:
    from controller.lowlevel.command import LowLevelCommand
    from controller.lowlevel.model_based import ModelBasedLowLevel
    from controller.lowlevel.policy import PolicyLowLevel
    from controller.params import Params
    from controller.plants.mujoco_go2w import MujocoGo2WPlant
    from controller.policy.files import load_policy

    params = Params()
    plant = MujocoGo2WPlant(params)
    z0 = np.zeros(8)
    z0[6] = 1.5
    plant.reset(z0)
    cmd = LowLevelCommand(a_x=0.5, m_psi=2.0, m_theta=3.0, v_target=1.5, psi_dot_target=0.3, lean_target=-0.1)
    with tempfile.TemporaryDirectory() as tmp:
        path, shipped = _policy_file(Path(tmp))
        pol = load_policy(path)
        obs = np.random.default_rng(0).normal(size=pol.spec.obs_dim).astype(np.float32)
        infer = _timed(lambda: pol.act(obs), calls)
        low = PolicyLowLevel(params, plant.geometry, plant.tau_max, path)
        update = _timed(lambda: low.update(cmd, plant), calls)
    model = ModelBasedLowLevel(params, plant.geometry, plant.tau_max)
    base = _timed(lambda: model.update(cmd, plant), calls)
    out = {"policy": str(path) if shipped else "random actor (no shipped policy)", "inference": _stats(infer),
           "policy_update": _stats(update), "model_based_update": _stats(base), "goal_inference_ms": GOAL_INFERENCE_MS}
    out["inference_vs_model_based"] = out["inference"]["median_ms"] / out["model_based_update"]["median_ms"]
    out["update_vs_model_based"] = out["policy_update"]["median_ms"] / out["model_based_update"]["median_ms"]
    out["meets_goal"] = out["inference"]["median_ms"] <= GOAL_INFERENCE_MS
    return out


def shipped_training() -> dict:
    """{policy name: its training's wall time and env steps (meta.json)} for every shipped policy."""
    from controller.policy.files import POLICY_DIR, available_policies

    out = {}
    for name in available_policies():
        meta = POLICY_DIR / name / "meta.json"
        if not meta.is_file():
            out[name] = {"error": f"no {meta}"}
            continue
        m = json.loads(meta.read_text())
        out[name] = {"wall_s": m.get("wall_s"), "wall_clock_s": m.get("wall_clock_s"), "env_steps": m.get("env_steps"),
                     "bc": m.get("bc"), "ppo": m.get("ppo"), "num_envs": m.get("num_envs"), "cpus": m.get("cpus")}
    return out


def bench_policy(calls: int = 2000, num_envs: int = 256, seconds: float = 5.0) -> dict:
    from rollrace.bench.policy_env import bench_env

    return {"inference": bench_inference(calls), "env": bench_env(num_envs=num_envs, seconds=seconds),
            "training": shipped_training()}


def format_policy(r: dict) -> str:
    i = r["inference"]
    lines = [
        f"policy inference (ONNX, one observation): median {i['inference']['median_ms']:.3f} ms, p99 "
        f"{i['inference']['p99_ms']:.3f} ms over {i['inference']['calls']} calls (goal <= {i['goal_inference_ms']} ms); "
        f"PolicyLowLevel.update median {i['policy_update']['median_ms']:.3f} ms vs ModelBasedLowLevel.update "
        f"{i['model_based_update']['median_ms']:.3f} ms in the same run (x{i['update_vs_model_based']:.2f}; "
        f"inference alone x{i['inference_vs_model_based']:.2f})",
    ]
    env = r["env"]
    for key, row in env.items():
        if isinstance(row, dict) and "policy_steps_per_s" in row:
            lines.append(f"training env {key} ({env['num_envs']} envs, {env['threads']} threads): "
                         f"{row['policy_steps_per_s']:.0f} policy steps/s"
                         + (f" (trained in; goal >= {env['goal_policy_steps_per_s']:.0f}: "
                            f"{'PASS' if row['meets_goal'] else 'MISS'}), " if row.get("trains_here") else ", ")
                         + f"{row['physics_steps_per_s']:.0f} physics steps/s, x{row['vs_bare_physics']:.2f} bare MuJoCo "
                         "on one core in the same run")
    for name, t in r["training"].items():
        if "error" in t:
            lines.append(f"shipped {name} training: not known ({t['error']})")
            continue
        clock = f", {t['wall_clock_s'] / 60:.1f} min for the whole command" if t.get("wall_clock_s") else ""
        lines.append(f"shipped {name} training: {t['wall_s'] / 60:.1f} min of training iterations{clock}, "
                     f"{t['env_steps']} env steps on {t.get('cpus')} CPU cores")
    return "\n".join(lines)
