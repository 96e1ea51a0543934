"""Training the RL low level: behaviour cloning of the model-based teacher, then PPO.

Phase 1 (DAgger, controller/rl/teacher.py): the actor, rsl-rl's own MLPModel built from the
same config the PPO runner uses (so its weights load into the runner as they are), is
regressed on the teacher's actions over the states that a beta-mix of teacher and student
actions visits, beta decaying to 0. Phase 2: PPO with GAE through rsl_rl.runners.OnPolicyRunner
on the env's RslVecEnv, from the cloned weights; the critic learns alone for a few iterations
first so its untrained values do not throw the clone away.

Everything lands in out_dir: train.toml (the config), spec.toml, bc.pt (phase 1 checkpoint:
iteration, actor, optimizer, DAgger data), ppo/ (rsl-rl's model_<it>.pt checkpoints and its
tensorboard event files), metrics.csv (one row per iteration of either phase), rsl_rl.log
(rsl-rl's console log), and at the end curve.png, policy.onnx + policy.toml and meta.json.
`train(..., resume=True)` continues from the newest checkpoint (phase and iteration).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import time
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from controller.params import Params, ParamsError, dump_params
from controller.policy.spec import OBS_DIM, default_spec, dump_spec, load_spec
from controller.rl.actor import freeze, latent_obs, actor_from_policy, build_actor, export_actor
from controller.rl.train_log import Metrics, Progress, plot_curve
from controller.rl.train_config import (
    TrainConfig, dump_train_config, load_train_config, rsl_rl_cfg, train_config_to_dict,
)

METRICS = "metrics.csv"
_LENGTHS = ("bc.iterations", "ppo.max_iterations")  # what a resumed run may change: it can be lengthened


# --------------------------------------------------------------------------- env metering


class MeteredEnv(VecEnv):
    """The env's RslVecEnv, plus the sums an iteration's report needs (reward per step, reward
    terms, finished episodes' lengths, falls). Delegates everything else to the wrapped env."""

    def __init__(self, inner: VecEnv, term_names: list[str]):
        self.inner = inner
        self.num_envs, self.num_actions = inner.num_envs, inner.num_actions
        self.max_episode_length, self.device, self.cfg = inner.max_episode_length, inner.device, inner.cfg
        self.term_names = list(term_names)
        self._ep = torch.zeros(self.num_envs)
        self.lengths: deque = deque(maxlen=200)  # finished episodes [steps]
        self.clear()

    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.inner.episode_length_buf

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        self.inner.episode_length_buf = value

    def clear(self) -> None:
        self.steps, self.reward_sum, self.falls = 0, 0.0, 0
        self.terms = dict.fromkeys(self.term_names, 0.0)

    def get_observations(self) -> TensorDict:
        return self.inner.get_observations()

    def step(self, actions: torch.Tensor):
        obs, rew, dones, extras = self.inner.step(actions)
        self.steps += 1
        self.reward_sum += float(rew.mean())
        for key, value in extras.get("log", {}).items():
            name = key.rsplit("/", 1)[-1]
            if name in self.terms:
                self.terms[name] += float(torch.as_tensor(value, dtype=torch.float).mean())
        self._ep += 1
        done = dones.reshape(-1).cpu() > 0
        if bool(done.any()):
            self.lengths.extend(self._ep[done].tolist())
            timeouts = extras.get("time_outs")
            fell = done & ~(timeouts.reshape(-1).cpu() > 0) if timeouts is not None else done
            self.falls += int(fell.sum())
            self._ep[done] = 0
        return obs, rew, dones, extras

    def report(self, dt: float) -> dict[str, float]:
        n = max(self.steps, 1)
        out = {"reward_per_step": self.reward_sum / n, "falls": self.falls,
               "episode_length_s": (float(np.mean(self.lengths)) * dt) if self.lengths else math.nan}
        out.update({name: v / n for name, v in self.terms.items()})
        return out


def make_env(config: TrainConfig, params: Params, spec, num_envs: int) -> MeteredEnv:
    from controller.rl.env import Go2WTrainEnv
    from controller.rl.vecenv import RslVecEnv

    env = Go2WTrainEnv(replace(config.env, num_envs=num_envs), params, spec)
    return MeteredEnv(RslVecEnv(env), [t.name for t in env.terms])


def raw_env(env: MeteredEnv):
    """The Go2WTrainEnv under the adapters (the teacher reads its plants)."""
    return env.inner.env


def _prepare(config: TrainConfig, out: Path, resume: bool, params: Params):
    """out_dir set up (fresh) or checked (resume); returns the spec."""
    stored = out / "train.toml"
    if resume:
        if not stored.is_file():
            raise ParamsError(f"{out}: nothing to resume (no train.toml)")
        a, b = _flat(train_config_to_dict(load_train_config(stored))), _flat(train_config_to_dict(config))
        diff = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k) and k not in _LENGTHS)
        if diff:
            raise ParamsError(f"{out}: the config differs from the run's train.toml in {', '.join(diff)}; "
                              "a resumed run may change only bc.iterations and ppo.max_iterations")
        dump_train_config(config, stored)  # a lengthened run records its new length
        return load_spec(out / "spec.toml")
    if stored.is_file():
        raise ParamsError(f"{out} already holds a training run: pass --resume or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    dump_train_config(config, stored)
    dump_params(params, out / "params.toml")  # the robot, rewards and randomization it trained on
    spec = default_spec(params)
    dump_spec(spec, out / "spec.toml")
    return spec


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def _device(config: TrainConfig) -> str:
    if config.device == "cuda" and not torch.cuda.is_available():
        raise ParamsError("device 'cuda' asked for, but torch sees no CUDA device (use --device cpu)")
    return config.device


# --------------------------------------------------------------------------- phase 1: DAgger


def _bc_phase(config: TrainConfig, out: Path, params: Params, spec, metrics: Metrics, bar: Progress,
              log) -> dict:
    from controller.rl.teacher import Teacher

    bc, device = config.bc, _device(config)
    ckpt_path = out / "bc.pt"
    env = make_env(config, params, spec, bc.num_envs)
    dt = raw_env(env).dt
    teacher = Teacher(raw_env(env), params, spec, leg_integral=bc.teacher_leg_integral)
    obs = env.get_observations()
    actor = build_actor(obs, config, env.num_actions).to(device)
    opt = torch.optim.Adam(actor.mlp.parameters(), lr=bc.lr)
    gen = torch.Generator().manual_seed(config.seed)
    data_x = torch.zeros(0, OBS_DIM)
    data_y = torch.zeros(0, env.num_actions)
    start = 0
    if ckpt_path.is_file():
        ck = torch.load(ckpt_path, weights_only=False, map_location=device)
        actor.load_state_dict(ck["actor"])
        opt.load_state_dict(ck["optimizer"])
        data_x, data_y, start = ck["data_x"], ck["data_y"], ck["iteration"] + 1
        gen.set_state(ck["generator"])
        metrics.keep("bc", ck["iteration"])
    else:
        metrics.keep("bc", -1)
    env_steps, wall = metrics.totals()
    for it in range(start, bc.iterations):
        t0 = time.perf_counter()
        beta = bc.beta(it)
        xs, ys = [], []
        env.clear()
        for _ in range(bc.steps_per_iteration):
            a_teacher = torch.as_tensor(teacher.act(), dtype=torch.float32)
            with torch.no_grad():
                a_student = actor(obs.to(device)).cpu()
            use_teacher = torch.rand(env.num_envs, generator=gen) < beta
            xs.append(latent_obs(actor, obs).cpu())
            ys.append(a_teacher)
            obs, _, dones, _ = env.step(torch.where(use_teacher[:, None], a_teacher, a_student))
            done = torch.nonzero(dones.reshape(-1) > 0).reshape(-1).numpy()
            if len(done):
                teacher.reset(done)
        data_x = torch.cat([data_x, *xs])[-bc.dataset_max:]
        data_y = torch.cat([data_y, *ys])[-bc.dataset_max:]
        if actor.obs_normalization:
            actor.obs_normalizer.update(torch.cat(xs).to(device))
        loss = _fit(actor, opt, data_x, data_y, bc.epochs, bc.batch_size, gen, device)
        env_steps += bc.num_envs * bc.steps_per_iteration
        wall += time.perf_counter() - t0
        row = {"phase": "bc", "iteration": it, "env_steps": env_steps, "wall_s": wall, "bc_loss": loss, "beta": beta,
               **{("r_" + k if k in env.term_names else k): v for k, v in env.report(dt).items()}}
        metrics.add(row)
        bar.update(row)
        print(f"bc {it}: " + " ".join(f"{k}={v}" for k, v in row.items()), file=log, flush=True)
        if (it + 1) % bc.save_interval == 0 or it + 1 == bc.iterations:
            torch.save({"iteration": it, "actor": actor.state_dict(), "optimizer": opt.state_dict(), "data_x": data_x,
                        "data_y": data_y, "generator": gen.get_state(), "config": train_config_to_dict(config)}, ckpt_path)
    raw_env(env).close()
    return actor.state_dict()


def _fit(actor, opt, x: torch.Tensor, y: torch.Tensor, epochs: int, batch: int, gen: torch.Generator,
         device: str) -> float:
    """Mean squared action error, `epochs` passes of minibatches; returns the last pass's mean."""
    n = len(x)
    last = math.nan
    for _ in range(epochs):
        perm = torch.randperm(n, generator=gen)
        total, count = 0.0, 0
        for s in range(0, n, batch):
            idx = perm[s:s + batch]
            xb, yb = x[idx].to(device), y[idx].to(device)
            loss = torch.mean((actor.mlp(actor.obs_normalizer(xb)) - yb) ** 2)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(actor.mlp.parameters(), 1.0)
            opt.step()
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        last = total / max(count, 1)
    return last


# --------------------------------------------------------------------------- phase 2: PPO


def _latest_model(folder: Path) -> Path | None:
    found = [(int(m.group(1)), p) for p in folder.glob("model_*.pt") if (m := re.fullmatch(r"model_(\d+)\.pt", p.name))]
    return max(found)[1] if found else None


def _ppo_phase(config: TrainConfig, out: Path, params: Params, spec, bc_state: dict | None, metrics: Metrics,
               bar: Progress, log):
    from rsl_rl.runners import OnPolicyRunner

    p, device = config.ppo, _device(config)
    env = make_env(config, params, spec, config.env.num_envs)
    dt = raw_env(env).dt
    with contextlib.redirect_stdout(log):
        runner = OnPolicyRunner(env, rsl_rl_cfg(config), log_dir=str(out / "ppo"), device=device)
    latest = _latest_model(out / "ppo")
    if latest is not None:
        runner.load(str(latest), map_location=device)
    elif bc_state is not None:
        runner.alg.actor.load_state_dict(bc_state)
    start = 0 if runner.current_learning_iteration is None else runner.current_learning_iteration + 1
    metrics.keep("ppo", start - 1)
    env_steps, wall = metrics.totals()
    alg, schedule = runner.alg, runner.alg.schedule
    per_iteration = env.num_envs * p.num_steps_per_env
    tick = {"t": time.perf_counter(), "steps": env_steps, "wall": wall}

    def warmup(frozen: bool) -> None:
        # critic only: the actor's parameters take no gradient, and the learning rate (shared by
        # both) does not follow the actor's KL, which is 0 while it is frozen
        freeze(alg.actor, frozen)
        alg.schedule = "fixed" if frozen else schedule

    def on_iteration(runner, it: int, loss: dict, stats: dict) -> None:
        if it + 1 == p.critic_warmup_iterations:
            warmup(False)
        now = time.perf_counter()
        tick["wall"] += now - tick["t"]
        tick["t"] = now
        tick["steps"] += per_iteration
        rep = env.report(dt)
        env.clear()
        row = {"phase": "ppo", "iteration": it, "env_steps": tick["steps"], "wall_s": tick["wall"],
               "value_loss": loss.get("value", math.nan), "surrogate_loss": loss.get("surrogate", math.nan),
               "noise_std": stats.get("Model/mean_policy_std", math.nan),
               "learning_rate": stats.get("Optimizer/learning_rate", math.nan),
               **{("r_" + k if k in env.term_names else k): v for k, v in rep.items()}}
        metrics.add(row)
        bar.update(row)

    warmup(start < p.critic_warmup_iterations)
    runner.iteration_callbacks.append(on_iteration)
    env.clear()
    if p.max_iterations > start:
        with contextlib.redirect_stdout(log):
            runner.learn(p.max_iterations - start, init_at_random_ep_len=start == 0)
    warmup(False)
    raw_env(env).close()
    return runner


# --------------------------------------------------------------------------- the whole run


def train(config: TrainConfig, out_dir, resume: bool = False, progress: bool = True,
          params: Params | None = None) -> dict:
    """Run (or resume) a training into out_dir; returns meta.json's content."""
    params = params or Params()
    out = Path(out_dir)
    spec = _prepare(config, out, resume, params)
    _device(config)
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    torch.manual_seed(config.seed)
    np.random.seed(config.seed)
    terms = [t.name for t in _term_names(params, config)]
    metrics = Metrics(out / METRICS, terms)
    done_before = len(metrics.rows())
    bar = Progress(progress, config.bc.iterations + config.ppo.max_iterations, done_before)
    try:
        with (out / "rsl_rl.log").open("a") as log:
            ppo_started = _latest_model(out / "ppo") is not None
            bc_state = None
            if config.init_policy and not ppo_started:
                env = make_env(config, params, spec, 1)
                bc_state = actor_from_policy(config, env.get_observations(), env.num_actions, spec)
                raw_env(env).close()
            elif config.bc.iterations > 0 and not ppo_started:
                bc_state = _bc_phase(config, out, params, spec, metrics, bar, log)
            runner = _ppo_phase(config, out, params, spec, bc_state, metrics, bar, log)
    finally:
        bar.close()
    actor = runner.alg.get_policy()
    export_actor(actor, spec, out / "policy.onnx")
    scores = {"ppo": score(actor, config, params, spec)}
    if (out / "bc.pt").is_file():
        clone = build_actor(runner.env.get_observations(), config, runner.env.num_actions)
        clone.load_state_dict(torch.load(out / "bc.pt", weights_only=False, map_location="cpu")["actor"])
        export_actor(clone, spec, out / "bc_policy.onnx")
        scores["bc"] = score(clone, config, params, spec)
    rows = metrics.rows()
    plot_curve(rows, out / "curve.png")
    return write_meta(config, out, rows, scores)


def score(actor, config: TrainConfig, params: Params, spec) -> dict:
    """The actor's mean action (no noise) on fresh episodes of the env: reward per step, its
    tracking terms and falls, over bc.score_steps steps of env.num_envs envs (seed + 1)."""
    steps = config.bc.score_steps
    if steps <= 0:
        return {}
    env = make_env(replace(config, env=replace(config.env, seed=config.env.seed + 1)), params, spec,
                   config.env.num_envs)
    actor = actor.cpu().eval()
    obs = env.get_observations()
    with torch.no_grad():
        for _ in range(steps):
            obs, _, _, _ = env.step(actor(obs))
    rep = env.report(raw_env(env).dt)
    raw_env(env).close()
    return {k: _finite(v) for k, v in rep.items()}


def _term_names(params: Params, config: TrainConfig):
    from controller.rl.rewards import reward_terms

    return reward_terms(params.rl.rewards, config.env.sigma, config.env.foot_force_threshold_n)


def _finite(v) -> float | None:
    x = float(v)
    return x if math.isfinite(x) else None


def write_meta(config: TrainConfig, out: Path, rows: list[dict], scores: dict | None = None) -> dict:
    """meta.json: wall time, env steps per phase and the final iteration's rewards."""

    def phase(name: str) -> dict:
        rs = [r for r in rows if r["phase"] == name]
        return {"iterations": len(rs)}

    last = rows[-1] if rows else {}
    bc_rows = [r for r in rows if r["phase"] == "bc"]
    meta = {
        "wall_s": float(last.get("wall_s", 0.0)),
        "env_steps": int(float(last.get("env_steps", 0))),
        "bc": {**phase("bc"), "env_steps": int(float(bc_rows[-1]["env_steps"])) if bc_rows else 0,
               "wall_s": float(bc_rows[-1]["wall_s"]) if bc_rows else 0.0,
               "final_loss": float(bc_rows[-1]["bc_loss"]) if bc_rows else None},
        "ppo": phase("ppo"),
        "num_envs": {"bc": config.bc.num_envs, "ppo": config.env.num_envs},
        "final": {k: _finite(v) for k, v in last.items() if k not in ("phase", "iteration") and v not in ("", None)},
        "score": scores or {},
        "device": config.device,
        "torch_threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2, allow_nan=False))
    return meta
