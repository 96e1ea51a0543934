"""The training env's settings (controller/rl/env.py): rates, episodes, commands, rewards' kernels,
terminations, robot model, seed. One frozen dataclass, loadable from a TOML table like
controller.params: unknown keys and bad values are one-line ParamsErrors.

Entries that default to None take their value from the run's Params, so the paper's numbers
live only in controller/params/paper.py (see `command_ranges`, `speed_range`, `tilt_limit`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from controller.params import Params, ParamsError
from controller.params.coerce import coerce, field_hints
from controller.params.rules import read_toml
from controller.policy.spec import M_PSI_SCALE_NM

Pair = tuple[float, float]
INTEGRATORS = ("", "euler", "implicitfast", "implicit", "rk4")
CONES = ("", "elliptic", "pyramidal")


@dataclass(frozen=True)
class EnvConfig:
    """Go2WTrainEnv settings. Rates: the paper's policy 50 Hz over a 500 Hz PD (physics_dt 0.002 s,
    decimation 10); 0.005 s / 4 is the fast variant (same 50 Hz policy)."""

    num_envs: int = 64
    physics_dt: float = 0.002  # [s] one MuJoCo step = one firmware PD tick
    decimation: int = 10  # physics steps per policy step
    # MuJoCo integrator: "" keeps the model's (ours: Euler, as the MuJoCo plant). The explicit PD
    # needs about 0.002 s; at 0.005 s use "implicitfast" (the PD's damping taken implicitly).
    integrator: str = ""
    # Friction cone: "" keeps the model's (ours: elliptic, as the plant). "pyramidal" halves the
    # contact solver's time in jerky driving but is another friction model than the plant's.
    cone: str = ""
    episode_s: float = 20.0
    threads: int = 0  # MuJoCo rollout threads (0: one per CPU core)
    seed: int = 0
    # Robot: None or "" = our MJCF (go2w_model.load_model); else any Go2-W MJCF, Unitree's included.
    model_path: str | None = None
    # Commands u = [a_x, M_psi, M_theta], each held for resample_s = U(lo, hi) seconds, then new.
    resample_s: Pair = (2.0, 6.0)
    a_x_range: Pair | None = None  # [m/s^2] None: params.mpc.bounds (a_x_min, a_x_max)
    m_psi_range: Pair = (-M_PSI_SCALE_NM, M_PSI_SCALE_NM)  # [N m] the spec's command scale
    m_theta_range: Pair | None = None  # [N m] None: +-params.mpc.bounds.m_theta_max
    trace_share: float = 0.5  # share of commands replayed from recorded MPC runs (0: uniform only)
    trace_dir: str = ""  # cache of the MPC's command traces (commands.record_mpc_traces); "" = none
    # Start speed of an episode [m/s] (None: U(0, v_max)); a_x is guarded to keep v in the MPC's bounds.
    init_speed: Pair | None = None
    # Tracking kernels exp(-err^2 / sigma^2), per input (a_x [m/s^2], M_psi [N m], M_theta [N m]).
    sigma: tuple[float, float, float] = (0.5, 2.5, 3.75)
    # Delivered command: first-order low-pass time constant [s] on its finite differences (0: off;
    # with the model-based low level driving, the 50 Hz differences are smooth: step-to-step noise
    # 0.01 m/s^2, 0.1 N m, 0.03 N m, so no lag is bought by default).
    delivered_filter_s: float = 0.0
    foot_force_threshold_n: float = 100.0  # tire force magnitude above this is penalized (~2x static)
    # Terminations: roll or pitch beyond tilt_limit_rad (None: params.mujoco.rollover_angle_rad);
    # any robot geom other than a tire touching the floor.
    tilt_limit_rad: float | None = None
    terminate_on_contact: bool = True
    # Randomization (params.rl.randomization) and observation noise (params.rl.obs_noise).
    randomize: bool = True
    obs_noise: bool = True
    impulse_s: float = 0.1  # the reset impulse's wrench acts for this long [s]

    def __post_init__(self) -> None:
        for name in ("num_envs", "decimation"):
            if getattr(self, name) < 1:
                raise ParamsError(f"env.{name} must be at least 1, got {getattr(self, name)!r}")
        for name in ("physics_dt", "episode_s"):
            if not getattr(self, name) > 0:
                raise ParamsError(f"env.{name} must be positive, got {getattr(self, name)!r}")
        for name in ("threads", "seed"):
            if getattr(self, name) < 0:
                raise ParamsError(f"env.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("resample_s", "a_x_range", "m_psi_range", "m_theta_range", "init_speed"):
            pair = getattr(self, name)
            if pair is not None and not pair[0] <= pair[1]:
                raise ParamsError(f"env.{name} ({pair[0]!r}, {pair[1]!r}) must be a range: low <= high")
        if not self.resample_s[0] > 0:
            raise ParamsError(f"env.resample_s must be positive, got {self.resample_s!r}")
        if not 0.0 <= self.trace_share <= 1.0:
            raise ParamsError(f"env.trace_share must be in [0, 1], got {self.trace_share!r}")
        if not all(s > 0 for s in self.sigma):
            raise ParamsError(f"env.sigma must be positive, got {self.sigma!r}")
        for name in ("delivered_filter_s", "foot_force_threshold_n", "impulse_s"):
            if getattr(self, name) < 0:
                raise ParamsError(f"env.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.integrator not in INTEGRATORS:
            known = ", ".join(map(repr, INTEGRATORS))
            raise ParamsError(f"env.integrator must be one of {known}, got {self.integrator!r}")
        if self.cone not in CONES:
            raise ParamsError(f"env.cone must be one of {', '.join(map(repr, CONES))}, got {self.cone!r}")
        if self.tilt_limit_rad is not None and not 0 < self.tilt_limit_rad <= math.pi:
            raise ParamsError(f"env.tilt_limit_rad must be in (0, pi], got {self.tilt_limit_rad!r}")

    # -- derived -------------------------------------------------------------------------

    @property
    def policy_dt(self) -> float:
        return self.physics_dt * self.decimation

    @property
    def max_episode_steps(self) -> int:
        return max(1, int(round(self.episode_s / self.policy_dt)))

    @property
    def robot_model(self) -> str | None:
        return self.model_path or None


def command_ranges(config: EnvConfig, params: Params) -> np.ndarray:
    """(3, 2) [low, high] of a_x, M_psi, M_theta: the config's, or the MPC's bounds."""
    b = params.mpc.bounds
    a_x = config.a_x_range if config.a_x_range is not None else (b.a_x_min, b.a_x_max)
    m_theta = config.m_theta_range if config.m_theta_range is not None else (-b.m_theta_max, b.m_theta_max)
    return np.array([a_x, config.m_psi_range, m_theta], dtype=float)


def speed_range(config: EnvConfig, params: Params) -> tuple[float, float]:
    """Start speeds U(lo, hi) [m/s]."""
    return config.init_speed if config.init_speed is not None else (0.0, params.mpc.bounds.v_max)


def tilt_limit(config: EnvConfig, params: Params) -> float:
    return config.tilt_limit_rad if config.tilt_limit_rad is not None else params.mujoco.rollover_angle_rad


# --------------------------------------------------------------------------- TOML


def env_config_from_dict(data: dict[str, Any] | None, base: EnvConfig = EnvConfig()) -> EnvConfig:
    """`base` with the entries of `data` (a TOML table) applied; unknown keys are an error."""
    if data is None:
        return base
    if not isinstance(data, dict):
        raise ParamsError("env config must be a table")
    hints = field_hints(EnvConfig)
    changes = {}
    for key, value in data.items():
        if key not in hints:
            raise ParamsError(f"unknown env config key 'env.{key}' (known: {', '.join(hints)})")
        changes[key] = coerce(hints[key], value, f"env.{key}", "env config")
    return replace(base, **changes)


def load_env_config(path: str | Path) -> EnvConfig:
    """EnvConfig from a TOML file (its top level, or its [env] table)."""
    data = read_toml(path, "env config")
    try:
        return env_config_from_dict(data.get("env", data) if isinstance(data.get("env"), dict) else data)
    except ParamsError as exc:
        raise ParamsError(f"{Path(path)}: {exc}") from None


def env_config_to_dict(config: EnvConfig) -> dict[str, Any]:
    """Plain dict (TOML-ready: None entries left out, they mean 'from params')."""
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(config).items() if v is not None}
