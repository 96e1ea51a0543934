"""Training configuration: the env, behaviour cloning (DAgger) of the teacher, PPO fine-tuning.

One frozen dataclass per phase, loadable from TOML like controller.params: unknown keys and
bad values are one-line ParamsErrors. `rsl_rl_cfg` turns the PPO part into the train_cfg dict
that rsl-rl-lib 6.1.0's OnPolicyRunner takes (runners/on_policy_runner.py, algorithms/ppo.py,
models/mlp_model.py); the actor and critic widths default to the paper's network
(Params().rl.network: [512, 256, 128], ELU), never re-typed here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

import tomli_w

from controller.params import Params, ParamsError
from controller.params.coerce import coerce, field_hints
from controller.params.rules import read_toml
from controller.rl.env_config import EnvConfig, env_config_from_dict

_ACTIVATIONS = ("elu", "selu", "relu", "crelu", "lrelu", "tanh", "sigmoid", "softplus", "gelu", "swish", "mish")


def _network() -> tuple[int, ...]:
    return tuple(Params().rl.network.hidden)


def _activation() -> str:
    return Params().rl.network.activation


_SECTION = {"BCConfig": "bc.", "PPOConfig": "ppo.", "TrainConfig": ""}


def _name(obj: Any, n: str) -> str:
    return f"train config '{_SECTION.get(type(obj).__name__, '')}{n}'"


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        if not getattr(obj, n) > 0:
            raise ParamsError(f"{_name(obj, n)} must be positive, got {getattr(obj, n)!r}")


def _at_least(obj: Any, lo: int, *names: str) -> None:
    for n in names:
        if getattr(obj, n) < lo:
            raise ParamsError(f"{_name(obj, n)} must be >= {lo}, got {getattr(obj, n)!r}")


def _unit(obj: Any, *names: str) -> None:
    for n in names:
        if not 0.0 <= getattr(obj, n) <= 1.0:
            raise ParamsError(f"{_name(obj, n)} must be in [0, 1], got {getattr(obj, n)!r}")


@dataclass(frozen=True)
class BCConfig:
    """Phase 1: behaviour cloning of the model-based low level with DAgger.

    Each iteration runs `num_envs` envs for `steps_per_iteration` policy steps; in each env and
    step the teacher's action is executed with probability beta (else the student's), beta
    falling linearly from `beta_start` to 0 at `beta_decay_iterations`, so the student ends up
    labelled on the states its own actions reach (DAgger). The teacher labels every visited
    state; the labels accumulate (the newest `dataset_max` kept) and the actor is regressed on
    them (MSE) for `epochs` passes per iteration.
    """

    iterations: int = 24
    num_envs: int = 32
    steps_per_iteration: int = 100
    beta_start: float = 1.0
    beta_decay_iterations: int = 12
    epochs: int = 3
    batch_size: int = 1024
    lr: float = 1e-3
    dataset_max: int = 40_000
    save_interval: int = 4
    # The teacher's leg-joint integral and diagonal warp loop carry state the policy cannot
    # observe (its labels would not be a function of the observation); off by default. On the
    # env the teacher tracked as well without them (reward per step 0.089 vs 0.086, 16 envs x 4 s).
    teacher_leg_integral: bool = False
    # Deterministic rollouts (no action noise) scoring the clone and the PPO result at the end.
    score_steps: int = 150

    def __post_init__(self) -> None:
        _at_least(self, 0, "iterations", "beta_decay_iterations", "score_steps")
        _at_least(self, 1, "num_envs", "steps_per_iteration", "epochs", "batch_size", "dataset_max", "save_interval")
        _unit(self, "beta_start")
        _positive(self, "lr")

    def beta(self, iteration: int) -> float:
        """Share of teacher actions executed at `iteration` (linear decay to 0)."""
        if self.beta_decay_iterations <= 0:
            return 0.0
        return self.beta_start * max(0.0, 1.0 - iteration / self.beta_decay_iterations)


@dataclass(frozen=True)
class PPOConfig:
    """Phase 2: PPO (with GAE) through rsl-rl's OnPolicyRunner, starting from the clone.

    The env count is env.num_envs. The actor starts from the behaviour-cloned weights with a
    small action noise (init_noise_std), since a large one would throw the clone off the states
    it was taught on; the critic starts untrained, so for `critic_warmup_iterations` only the
    critic learns (the actor's parameters are frozen) before its advantages move the actor.
    """

    max_iterations: int = 150
    num_steps_per_env: int = 24
    save_interval: int = 25
    actor_hidden: tuple[int, ...] = field(default_factory=_network)
    critic_hidden: tuple[int, ...] = field(default_factory=_network)
    activation: str = field(default_factory=_activation)
    obs_normalization: bool = True
    init_noise_std: float = 0.05
    learning_rate: float = 3e-4
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    clip_param: float = 0.2
    gamma: float = 0.99
    lam: float = 0.95
    value_loss_coef: float = 1.0
    entropy_coef: float = 0.0  # no bonus pushing the noise up: the clone needs little exploration
    desired_kl: float = 0.01
    max_grad_norm: float = 1.0
    schedule: str = "adaptive"
    critic_warmup_iterations: int = 10
    actor_obs: tuple[str, ...] = ("policy",)
    critic_obs: tuple[str, ...] = ("critic",)

    def __post_init__(self) -> None:
        _at_least(self, 0, "max_iterations", "critic_warmup_iterations")
        _at_least(self, 1, "num_steps_per_env", "save_interval", "num_learning_epochs", "num_mini_batches")
        _positive(self, "init_noise_std", "learning_rate", "clip_param", "desired_kl", "max_grad_norm", "gamma")
        _unit(self, "gamma", "lam")
        if self.value_loss_coef < 0 or self.entropy_coef < 0:
            raise ParamsError("train config 'ppo.value_loss_coef' and 'ppo.entropy_coef' must be >= 0")
        for name in ("actor_hidden", "critic_hidden"):
            widths = getattr(self, name)
            if not widths or any(int(w) != w or w < 1 for w in widths):
                raise ParamsError(f"{_name(self, name)} must be a non-empty list of positive integers, got {list(widths)}")
        if self.activation not in _ACTIVATIONS:
            raise ParamsError(f"{_name(self, 'activation')} {self.activation!r} is not one of {', '.join(_ACTIVATIONS)}")
        if self.schedule not in ("fixed", "adaptive"):
            raise ParamsError(f"{_name(self, 'schedule')} must be 'fixed' or 'adaptive', got {self.schedule!r}")
        for name in ("actor_obs", "critic_obs"):
            if not getattr(self, name):
                raise ParamsError(f"{_name(self, name)} must name at least one observation group")


@dataclass(frozen=True)
class TrainConfig:
    env: EnvConfig = field(default_factory=EnvConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    seed: int = 0
    device: str = "cpu"  # "cuda" trains the networks on the GPU (the env stays on the CPU)
    # torch's intra-op threads (0: torch's default). 1 on a small CPU: the env's MuJoCo threads
    # run between the network's calls, and two torch threads on two busy cores were slower.
    torch_threads: int = 1
    # PPO from a trained policy instead of the clone: a shipped policy's name (e.g. "go2w_rl") or
    # an ONNX file that export_onnx wrote (a plain MLP, normalization folded into its first
    # layer, so the actor runs without rsl-rl's observation normalizer; the critic keeps it).
    # Its spec must be the run's (default_spec): the weights mean nothing under another.
    init_policy: str = ""

    def __post_init__(self) -> None:
        if self.init_policy and self.bc.iterations > 0:
            raise ParamsError("train config 'init_policy' starts PPO from a trained policy: set bc.iterations = 0")
        if self.device not in ("cpu", "cuda"):
            raise ParamsError(f"{_name(self, 'device')} must be 'cpu' or 'cuda', got {self.device!r}")
        _at_least(self, 0, "seed", "torch_threads")


def rsl_rl_cfg(cfg: TrainConfig) -> dict[str, Any]:
    """The train_cfg dict of rsl-rl-lib 6.1.0's OnPolicyRunner for `cfg.ppo`."""
    p = cfg.ppo
    return {
        "num_steps_per_env": p.num_steps_per_env,
        "max_iterations": p.max_iterations,
        "save_interval": p.save_interval,
        "obs_groups": {"actor": list(p.actor_obs), "critic": list(p.critic_obs)},
        "logger": "tensorboard",
        "run_name": "go2w_rl",
        "check_for_nan": True,
        "algorithm": {
            "class_name": "PPO",
            "num_learning_epochs": p.num_learning_epochs,
            "num_mini_batches": p.num_mini_batches,
            "clip_param": p.clip_param,
            "gamma": p.gamma,
            "lam": p.lam,
            "value_loss_coef": p.value_loss_coef,
            "entropy_coef": p.entropy_coef,
            "learning_rate": p.learning_rate,
            "max_grad_norm": p.max_grad_norm,
            "use_clipped_value_loss": True,
            "schedule": p.schedule,
            "desired_kl": p.desired_kl,
        },
        "actor": {
            "class_name": "MLPModel",
            "hidden_dims": list(p.actor_hidden),
            "activation": p.activation,
            "obs_normalization": p.obs_normalization and not cfg.init_policy,
            "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": p.init_noise_std,
                                 "std_type": "scalar"},
        },
        "critic": {
            "class_name": "MLPModel",
            "hidden_dims": list(p.critic_hidden),
            "activation": p.activation,
            "obs_normalization": p.obs_normalization,
        },
    }


# --------------------------------------------------------------------------- TOML


def _apply(obj: Any, data: Any, where: str) -> Any:
    if not isinstance(data, dict):
        raise ParamsError(f"train config '{where.rstrip('.') or 'top'}' must be a table")
    known = {f.name for f in fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in data.items():
        if key not in known:
            raise ParamsError(f"unknown train config key '{where + key}' (known: {', '.join(sorted(known))})")
        current = getattr(obj, key)
        if is_dataclass(current):
            changes[key] = _apply(current, value, f"{where}{key}.")
        else:
            changes[key] = coerce(field_hints(type(obj))[key], value, where + key, "train config")
    return replace(obj, **changes)


def train_config_from_dict(data: dict[str, Any]) -> TrainConfig:
    """TrainConfig from nested tables (env, bc, ppo, seed, device); defaults for what is absent."""
    if not isinstance(data, dict):
        raise ParamsError("the train config must be a table")
    data = dict(data)
    env_data = data.pop("env", {})
    env = env_config_from_dict(env_data)
    return replace(_apply(TrainConfig(), data, ""), env=env)


CONFIG_DIR = Path(__file__).parent / "configs"  # the shipped train configs, by name


def shipped_configs() -> list[str]:
    return ["default"] + sorted(p.stem for p in CONFIG_DIR.glob("*.toml"))


def resolve_train_config(name_or_path: str | Path) -> TrainConfig:
    """'default' (TrainConfig()), a shipped config's name (controller/rl/configs/NAME.toml) or a
    TOML file; ParamsError (one line) otherwise."""
    text = str(name_or_path).strip()
    if text == "default":
        return TrainConfig()
    if (CONFIG_DIR / f"{text}.toml").is_file() and not Path(text).exists():
        return load_train_config(CONFIG_DIR / f"{text}.toml")
    if not Path(text).is_file():
        raise ParamsError(f"train config {text!r}: neither a shipped config ({', '.join(shipped_configs())}) nor a file")
    return load_train_config(text)


def load_train_config(path: str | Path) -> TrainConfig:
    """Read a train config TOML; every problem is one ParamsError line naming the file."""
    data = read_toml(path, "train config")
    try:
        return train_config_from_dict(data)
    except ParamsError as exc:
        raise ParamsError(f"{Path(path)}: {exc}") from None


def train_config_to_dict(cfg: TrainConfig) -> dict[str, Any]:
    """Plain nested dict (TOML-ready); None values dropped (TOML has no null)."""

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items() if v is not None}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    return clean(asdict(cfg))


def dump_train_config(cfg: TrainConfig, path: str | Path) -> Path:
    p = Path(path)
    p.write_text("# Training config (controller/rl/train_config.py)\n" + tomli_w.dumps(train_config_to_dict(cfg)))
    return p
