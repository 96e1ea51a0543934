"""Closed-loop DAgger: the policy learns the model-based low level's targets on the states of
real MPC laps.

The training env samples commands over the MPC's envelope, but a lap visits states it rarely
draws (3 m/s into a corner with the plan's yaw moment, roll ON leaning, roll OFF not) and a
cloned policy's small errors compound there: the env-trained policy rolled the MuJoCo robot
over in the first corner. So the last phase drives the real loop (controller.loop: raceline,
MPC at 10 Hz, the 50 Hz low level, the MuJoCo plant at 500 Hz), roll ON and OFF, with a low
level that runs the policy and the teacher side by side on the same measured state: each step
the teacher's targets become the label of the policy's observation (its action through the
spec's inverse map, controller.rl.teacher), and the step executes the teacher's action with
probability beta, else the policy's (DAgger, Ross et al. 2011). beta decays to 0, so the last
iterations collect the states the policy itself visits. The policy is refit on all data so far.

The observation is the runner's own (controller.policy.observation, the executed previous
action), with the paper's observation noise on the stored copy so the policy is fit to the
sensors it will get. The input normalization is folded into the first layer at export: the
file is a plain MLP the runner loads like any other.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from controller.lowlevel.command import LowLevelCommand
from controller.lowlevel.model_based import ModelBasedLowLevel
from controller.params import Params, ParamsError
from controller.policy.action import action_to_joint
from controller.policy.export import mlp_actor
from controller.policy.observation import OBS_SLICES
from controller.policy.sensing import observe
from controller.policy.spec import PolicySpec
from controller.rl.teacher import teacher_action
from controller.robot.legs import JointTargets


@dataclass(frozen=True)
class LoopDaggerConfig:
    """Closed-loop DAgger settings (not in the paper)."""

    iterations: int = 12  # data collection + refit rounds after the teacher's own laps
    laps: int = 2  # per run; each round drives roll ON and roll OFF at every v_max
    # (3.0 and 2.5 with flying starts made the first shipped policy; 3.0 alone with both starts
    # then lapped at v_max 2.5 and 2.0 too, flying and standing)
    v_max: tuple[float, ...] = (3.0,)
    # Start of each run (controller.loop.STARTS), every v_max driven from each. A policy taught
    # on flying starts only rolled the robot over from rest: the MPC asks for a_x_max for a second
    # or more there, a state flying laps never visit (and the robot over DDS starts at rest).
    starts: tuple[str, ...] = ("flying", "standing")
    beta_start: float = 0.7  # share of teacher steps in the first policy round (round 0: teacher only)
    beta_decay: float = 0.75  # beta_k = beta_start * decay^(k-1); the last round runs the policy alone
    # (0.6 and 0.5 over 6 rounds: the teacher's share fell faster than the policy learned, and
    # from beta 0.3 on the roll ON runs rolled over)
    candidates: int = 4  # the last rounds' policies, each driven alone; the best is the result
    epochs: int = 40
    batch_size: int = 1024
    lr: float = 1e-3
    obs_noise: bool = True
    decorrelate_last_action: bool = True
    # The teacher's PI integrators (speed, yaw rate, roll, leg joints, warp) hold up to 0.5 m/s,
    # 1.5 rad/s and 0.3 rad of state that no observation shows, so a clone averages over them.
    # Without them the model-based low level still laps (MuJoCo, v_max 3, 2 laps: roll ON 9.59 s,
    # OFF 9.78 s against 8.56 s with them) and its targets are a function of what the policy sees.
    teacher_integrators: bool = False
    seed: int = 0

    def __post_init__(self) -> None:
        if self.iterations < 1 or self.laps < 1 or not self.v_max:
            raise ParamsError("loop DAgger needs iterations >= 1, laps >= 1 and at least one v_max")
        from controller.loop import STARTS

        bad = [s for s in self.starts if s not in STARTS]
        if not self.starts or bad:
            raise ParamsError(f"loop DAgger starts must be some of {', '.join(STARTS)}, got {', '.join(bad) or 'none'}")
        if self.candidates < 1:
            raise ParamsError(f"loop DAgger candidates must be >= 1, got {self.candidates}")
        if not 0.0 <= self.beta_start <= 1.0 or not 0.0 <= self.beta_decay <= 1.0:
            raise ParamsError("loop DAgger beta_start and beta_decay must lie in [0, 1]")

    def beta(self, k: int) -> float:
        """Round k's share of teacher steps (0: the teacher's laps; last: the policy alone)."""
        if k == 0:
            return 1.0
        if k >= self.iterations:
            return 0.0
        return self.beta_start * self.beta_decay ** (k - 1)


class MixedLowLevel:
    """The loop's low level during collection: teacher and policy on one state, one executes."""

    def __init__(self, teacher: ModelBasedLowLevel, student: Callable[[np.ndarray], np.ndarray],
                 spec: PolicySpec, beta: float, rng: np.random.Generator, noise: np.ndarray | None):
        self.teacher, self.student, self.spec, self.beta, self.rng, self.noise = teacher, student, spec, beta, rng, noise
        self.kp, self.kd = teacher.kp, teacher.kd
        self.obs: list[np.ndarray] = []
        self.labels: list[np.ndarray] = []
        self.reset()

    def reset(self) -> None:
        self.teacher.reset()
        self.last_action = np.zeros(self.spec.action_dim)
        self.last: dict = {}

    def update(self, cmd: LowLevelCommand, plant) -> JointTargets:
        obs = observe(plant, cmd, self.last_action, self.spec)
        label = teacher_action(self.teacher.update(cmd, plant), self.spec)
        stored = obs if self.noise is None else obs + self.rng.uniform(-1.0, 1.0, obs.shape) * self.noise
        self.obs.append(stored)
        self.labels.append(label)
        use_teacher = self.beta >= 1.0 or (self.beta > 0.0 and self.rng.random() < self.beta)
        action = label if use_teacher else np.clip(self.student(obs), -self.spec.action.clip, self.spec.action.clip)
        self.last_action = np.asarray(action, dtype=float)
        q_des, qd_des, kp, kd = action_to_joint(self.last_action, self.spec)
        return JointTargets(q_des=q_des, qd_des=qd_des, kp=kp, kd=kd)


TEACHER_INTEGRATORS = ("v_ki", "yaw_ki", "roll_ki", "leg_ki", "warp_ki")


def teacher_params(params: Params, integrators: bool) -> Params:
    """The teacher's parameters: the run's, with the PI integrators off unless asked for."""
    if integrators:
        return params
    from controller.params import with_overrides

    return with_overrides(params, {"model_based": {k: 0.0 for k in TEACHER_INTEGRATORS}})


def noise_vector(spec: PolicySpec, params: Params) -> np.ndarray:
    """The paper's observation noise table (uniform +-) in observation units (spec scales)."""
    n = params.rl.obs_noise
    o = spec.observation
    v = np.zeros(spec.obs_dim)
    v[OBS_SLICES["lin_vel"]] = n.lin_vel * o.lin_vel
    v[OBS_SLICES["ang_vel"]] = n.ang_vel * o.ang_vel
    v[OBS_SLICES["joint_pos"]] = n.joint_pos * o.joint_pos
    v[OBS_SLICES["joint_vel"]] = n.joint_vel * o.joint_vel
    return v


STD_FLOOR = 0.05  # [observation units]


class NormalizedActor(torch.nn.Module):
    """(obs - mean) / std -> MLP; `folded()` is the same function as one plain MLP."""

    def __init__(self, mlp: torch.nn.Sequential, mean: np.ndarray, std: np.ndarray):
        super().__init__()
        self.mlp = mlp
        self.register_buffer("mean", torch.as_tensor(mean, dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(std, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.mlp((x - self.mean) / self.std)

    def folded(self) -> torch.nn.Sequential:
        """W' = W / std, b' = b - W' mean: the normalization inside the first layer."""
        import copy

        out = copy.deepcopy(self.mlp)
        first = out[0]
        with torch.no_grad():
            w = first.weight / self.std
            first.bias.copy_(first.bias - w @ self.mean)
            first.weight.copy_(w)
        return out


def fit(obs: np.ndarray, labels: np.ndarray, params: Params, cfg: LoopDaggerConfig,
        init: NormalizedActor | None = None, log: Callable[[str], None] = print) -> NormalizedActor:
    """Least-squares fit of the actor to the teacher's actions (warm start from `init`)."""
    net = params.rl.network
    mean = obs.mean(axis=0)  # (the shuffle below keeps every column's mean and spread)
    # A floor on the spread: the teacher holds the hips at the stance (action ~0, spread ~1e-4),
    # so a 1e-3 floor made the student's first small hip action a 60-sigma input and it diverged.
    std = np.maximum(obs.std(axis=0), STD_FLOOR)
    mlp = init.mlp if init is not None else mlp_actor(net.hidden, net.activation, seed=cfg.seed)
    actor = NormalizedActor(mlp, mean, std)
    if cfg.decorrelate_last_action:
        # Copycat: the teacher's next action is nearly its last one, so a clone fit on true
        # previous actions learns a_t ~ a_{t-1}, which in closed loop integrates its own error
        # (the first clone diverged within 3 steps). Shuffled across samples, a_{t-1} keeps its
        # range but carries nothing about the label: the fit has to read the state.
        obs = obs.copy()
        sl = OBS_SLICES["last_action"]
        obs[:, sl] = obs[np.random.default_rng(cfg.seed).permutation(len(obs)), sl]
    x = torch.as_tensor(obs, dtype=torch.float32)
    y = torch.as_tensor(labels, dtype=torch.float32)
    opt = torch.optim.Adam(actor.parameters(), lr=cfg.lr)
    gen = torch.Generator().manual_seed(cfg.seed)
    n = len(x)
    for epoch in range(cfg.epochs):
        perm = torch.randperm(n, generator=gen)
        total = 0.0
        for i in range(0, n, cfg.batch_size):
            idx = perm[i:i + cfg.batch_size]
            loss = torch.mean((actor(x[idx]) - y[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(idx)
        actor.fit_mse = total / n
    log(f"  fit: {n} samples, action MSE {actor.fit_mse:.4f}")
    return actor


def _student_fn(actor: NormalizedActor | None, action_dim: int) -> Callable[[np.ndarray], np.ndarray]:
    if actor is None:
        return lambda obs: np.zeros(action_dim)
    actor.eval()

    def act(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return actor(torch.as_tensor(obs, dtype=torch.float32)[None])[0].numpy().astype(float)
    return act


@dataclass
class RoundResult:
    k: int
    beta: float
    samples: int
    runs: list[dict] = field(default_factory=list)
    fit_mse: float | None = None  # the refit after this round, on all data so far


def collect(track, raceline_for: Callable[[float], object], params: Params, spec: PolicySpec, cfg: LoopDaggerConfig,
            actor: NormalizedActor | None, k: int, model_path=None) -> tuple[np.ndarray, np.ndarray, RoundResult]:
    """One round: roll ON and OFF runs at every v_max and start with the mixed low level; (obs, labels)."""
    from controller.loop import RunLoop
    from controller.params import with_v_max
    from controller.plants.mujoco_go2w import MujocoGo2WPlant

    beta = cfg.beta(k)
    rng = np.random.default_rng(cfg.seed + 1000 * k)
    noise = noise_vector(spec, params) if cfg.obs_noise else None
    obs, labels = [], []
    res = RoundResult(k, beta, 0)
    for v_max, start, roll in ((v, s, r) for v in cfg.v_max for s in cfg.starts for r in (True, False)):
        p = with_v_max(params, v_max)
        plant = MujocoGo2WPlant(p, model_path=model_path, seed=cfg.seed + k)
        loop = RunLoop(track, raceline_for(v_max), plant, p, roll=roll, laps=cfg.laps, seed=cfg.seed + k,
                       start=start)
        teacher = ModelBasedLowLevel(teacher_params(p, cfg.teacher_integrators), plant.geometry, plant.tau_max)
        mixed = MixedLowLevel(teacher, _student_fn(actor, spec.action_dim), spec,
                              beta, rng, noise)
        loop.lowlevel = mixed
        result = loop.run()
        obs += mixed.obs
        labels += mixed.labels
        res.runs.append({"v_max": v_max, "start": start, "roll": roll, "status": result.status,
                         "laps": len(result.laps)})
    res.samples = len(obs)
    return np.asarray(obs), np.asarray(labels), res


def loop_dagger(track, raceline_for: Callable[[float], object], params: Params, spec: PolicySpec,
                cfg: LoopDaggerConfig = LoopDaggerConfig(), log: Callable[[str], None] = print,
                model_path=None, on_round: Callable[[int, NormalizedActor, RoundResult], None] | None = None,
                ) -> tuple[NormalizedActor, list[RoundResult]]:
    """Round 0: the teacher's own laps; rounds 1..iterations: the mixed low level with beta
    decaying to 0; the actor refit on all data after every round. Returns the last actor and
    each round's runs (status and laps: how far the policy itself got); on_round(k, actor,
    result) after each refit."""
    all_obs: list[np.ndarray] = []
    all_labels: list[np.ndarray] = []
    actor = None
    rounds = []
    for k in range(cfg.iterations + 1):
        t0 = time.perf_counter()
        o, y, res = collect(track, raceline_for, params, spec, cfg, actor, k, model_path)
        all_obs.append(o)
        all_labels.append(y)
        rounds.append(res)
        runs = ", ".join(f"{'ON' if r['roll'] else 'OFF'}@{r['v_max']:g}{' standing' if r['start'] == 'standing' else ''}: "
                         f"{r['status']} {r['laps']} laps" for r in res.runs)
        log(f"round {k} (beta {res.beta:.2f}): {res.samples} samples in {time.perf_counter() - t0:.0f} s; {runs}")
        actor = fit(np.concatenate(all_obs), np.concatenate(all_labels), params, cfg, init=actor, log=log)
        res.fit_mse = actor.fit_mse
        if on_round is not None:
            on_round(k, actor, res)  # e.g. keep each round's policy: the last is not always the best
    return actor, rounds


def pick_best(track, raceline_for, params: Params, spec: PolicySpec, cfg: LoopDaggerConfig,
              actors: dict[int, NormalizedActor], log: Callable[[str], None] = print, model_path=None,
              ) -> tuple[int, dict[int, dict]]:
    """Each candidate's policy alone (beta 0) on the rounds' runs (roll ON and OFF at every
    v_max); the best completes the most runs, then the most laps, then is the later round.
    DAgger's last refit is not always its best policy, and the task decides, not the fit error."""
    scores: dict[int, dict] = {}
    for k, actor in actors.items():
        _, _, res = collect(track, raceline_for, params, spec, cfg, actor, cfg.iterations, model_path)
        scores[k] = {"completed": sum(r["status"] == "completed" for r in res.runs),
                     "laps": sum(r["laps"] for r in res.runs), "runs": res.runs}
        log(f"candidate round {k}: {scores[k]['completed']}/{len(res.runs)} runs completed, {scores[k]['laps']} laps")
    best = max(scores, key=lambda k: (scores[k]["completed"], scores[k]["laps"], k))
    return best, scores


def export_loop_policy(actor: NormalizedActor, spec: PolicySpec, path) -> Path:
    """The folded plain MLP as ONNX + spec (what the runner loads)."""
    from controller.policy.export import export_onnx

    return export_onnx(actor.folded(), spec, Path(path))


def plot_rounds(rounds: list[RoundResult], path) -> Path:
    """Laps completed per round (of all runs' laps) against beta, and the fit's action MSE."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    k = [r.k for r in rounds]
    done = [sum(run["laps"] for run in r.runs) / max(1, len(r.runs)) for r in rounds]
    fig, ax = plt.subplots(figsize=(8, 4.2))
    ax.plot(k, done, "o-", color="tab:blue", label="laps completed per run")
    ax.plot(k, [r.beta * max(done + [1]) for r in rounds], "--", color="tab:gray", label="teacher share (beta, scaled)")
    ax.set_xlabel("round (0: the teacher's laps)")
    ax.set_ylabel("laps per run", color="tab:blue")
    ax2 = ax.twinx()
    ax2.semilogy(k, [r.fit_mse for r in rounds], "s-", color="tab:red")
    ax2.set_ylabel("fit: action MSE", color="tab:red")
    ax.legend(loc="lower left")
    ax.set_title("Go2-W RL low level: closed-loop DAgger on MPC laps (MuJoCo)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
