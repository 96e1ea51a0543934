"""What a policy network expects, read from the TOML file beside it (`policy.toml`).

A policy is trained somewhere (our env, Isaac Lab, mjlab) with its own joint order, standing
pose, observation scales and PD gains; the spec says which, so the runner can feed any such
network our robot's state. Layout of the observation (53) and action (16) is the paper's
(sec. Policy Architecture), fixed; only the order of joints and the scalings vary.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import tomli_w

from controller.params import ModelBasedParams, Params, ParamsError
from controller.params.rules import read_toml
from controller.robot.names import ACTUATOR_NAMES
from controller.robot.legs import N_JOINT, N_LEG

OBS_DIM = 53  # 3 + 3 + 3 + 12 + 16 + 16
ACTION_DIM = N_JOINT
# The yaw moment's command scale [N m]: the MPC has no hard bound on M_psi, 10 N m is the size
# of the moments it asks for on the paper's track (a_x and M_theta use their hard bounds).
M_PSI_SCALE_NM = 10.0
_SDK_INDEX = {name: i for i, name in enumerate(ACTUATOR_NAMES)}


@dataclass(frozen=True)
class ObservationSpec:
    """Scales of the observation terms (obs = term * scale), then the whole vector clipped."""

    lin_vel: float = 1.0
    ang_vel: float = 0.25
    command: tuple[float, float, float] = (1.0, 1.0, 1.0)  # a_x, M_psi, M_theta
    joint_pos: float = 1.0
    joint_vel: float = 0.05
    last_action: float = 1.0
    clip: float = 100.0


@dataclass(frozen=True)
class ActionSpec:
    """a clipped to +-clip; q_des = default + leg_scale a_leg; qd_des_wheel = wheel_scale a_wheel."""

    clip: float = 10.0
    leg_scale: float = 0.25
    wheel_scale: float = 10.0  # [rad/s]


@dataclass(frozen=True)
class PDSpec:
    """The firmware PD gains (eq. PD) the policy was trained with, in the policy's joint order."""

    kp: tuple[float, ...] = ()
    kd: tuple[float, ...] = ()


@dataclass(frozen=True)
class PolicySpec:
    """A policy's joint order (16 names, ours spelled as ACTUATOR_NAMES), standing pose (12 leg
    angles in the policy's leg order: the legs among joint_order, in that order), scales, gains.

    Index maps (cached): `sdk_of_joint[i]` is the SDK index of joint_order[i], so an SDK-order
    array x becomes policy order as x[..., sdk_of_joint] and back as y[..., policy_of_sdk].
    """

    joint_order: tuple[str, ...]
    default_angles: tuple[float, ...]
    observation: ObservationSpec = field(default_factory=ObservationSpec)
    action: ActionSpec = field(default_factory=ActionSpec)
    pd: PDSpec = field(default_factory=PDSpec)
    obs_dim: int = OBS_DIM
    action_dim: int = ACTION_DIM

    def __post_init__(self) -> None:
        order = tuple(_joint_name(n) for n in self.joint_order)
        object.__setattr__(self, "joint_order", order)
        if len(order) != N_JOINT:
            raise ParamsError(f"joint_order has {len(order)} joints, the Go2-W has {N_JOINT}")
        dup = sorted({n for n in order if order.count(n) > 1})
        if dup:
            raise ParamsError(f"joint_order names {', '.join(dup)} twice")
        unknown = [n for n in order if n not in _SDK_INDEX]
        if unknown:
            raise ParamsError(f"joint_order: unknown joint {unknown[0]!r} (use {ACTUATOR_NAMES[0]} ... {ACTUATOR_NAMES[-1]})")
        for name, value, n in (("default_angles", self.default_angles, N_LEG), ("pd.kp", self.pd.kp, N_JOINT),
                               ("pd.kd", self.pd.kd, N_JOINT), ("observation.command", self.observation.command, 3)):
            _check_numbers(name, value, n)
        object.__setattr__(self, "default_angles", tuple(float(a) for a in self.default_angles))
        for name, value in (("observation.clip", self.observation.clip), ("action.clip", self.action.clip)):
            if not value > 0:
                raise ParamsError(f"{name} must be positive, got {value!r}")
        if self.obs_dim != OBS_DIM or self.action_dim != ACTION_DIM:
            raise ParamsError(f"obs_dim/action_dim are {self.obs_dim}/{self.action_dim}; the paper's layout "
                              f"is {OBS_DIM}/{ACTION_DIM}")

    # -- index maps (numpy, built once per spec) ---------------------------------------

    @cached_property
    def sdk_of_joint(self) -> np.ndarray:
        """(16,) SDK index of each policy joint."""
        return np.array([_SDK_INDEX[n] for n in self.joint_order])

    @cached_property
    def policy_of_sdk(self) -> np.ndarray:
        """(16,) policy index of each SDK joint (the inverse permutation)."""
        return np.argsort(self.sdk_of_joint)

    @cached_property
    def leg_slots(self) -> np.ndarray:
        """(12,) positions in joint_order (and in the action) that are leg joints, in order."""
        return np.flatnonzero(self.sdk_of_joint < N_LEG)

    @cached_property
    def wheel_slots(self) -> np.ndarray:
        """(4,) positions in joint_order (and in the action) that are wheels, in order."""
        return np.flatnonzero(self.sdk_of_joint >= N_LEG)

    @cached_property
    def sdk_of_leg(self) -> np.ndarray:
        """(12,) SDK index of each leg in the policy's leg order (the order of default_angles)."""
        return self.sdk_of_joint[self.leg_slots]

    @cached_property
    def default_angles_array(self) -> np.ndarray:
        return np.asarray(self.default_angles, dtype=float)


def _joint_name(name: object) -> str:
    s = str(name)
    return s[: -len("_joint")] if s.endswith("_joint") else s


def _check_numbers(name: str, value, n: int) -> None:
    try:
        a = [float(x) for x in value]
    except (TypeError, ValueError):
        raise ParamsError(f"{name} must be a list of {n} numbers") from None
    if len(a) != n:
        raise ParamsError(f"{name} has {len(a)} entries, expected {n}")
    if not all(math.isfinite(x) for x in a):
        raise ParamsError(f"{name} has a non-finite entry")


def model_based_gains(p: ModelBasedParams) -> tuple[np.ndarray, np.ndarray]:
    """(kp, kd) (16, SDK order) of the model-based low level: hips, thighs and calves, wheels (kp 0)."""
    kp, kd = np.empty(N_JOINT), np.empty(N_JOINT)
    kp[0:N_LEG:3], kd[0:N_LEG:3] = p.kp_hip, p.kd_hip
    kp[1:N_LEG:3], kd[1:N_LEG:3] = p.kp_leg, p.kd_leg
    kp[2:N_LEG:3], kd[2:N_LEG:3] = p.kp_leg, p.kd_leg
    kp[N_LEG:], kd[N_LEG:] = 0.0, p.kd_wheel
    return kp, kd


def default_spec(params: Params = Params()) -> PolicySpec:
    """Our own spec: SDK joint order, our stance, the model-based low level's gains, and
    commands scaled by their bounds (a_x_max, M_PSI_SCALE_NM, m_theta_max)."""
    b = params.mpc.bounds
    kp, kd = model_based_gains(params.model_based)
    return PolicySpec(
        joint_order=ACTUATOR_NAMES,
        default_angles=tuple(float(a) for a in np.tile(params.go2w.stance, 4)),
        observation=ObservationSpec(command=(1.0 / b.a_x_max, 1.0 / M_PSI_SCALE_NM, 1.0 / b.m_theta_max)),
        pd=PDSpec(kp=tuple(float(x) for x in kp), kd=tuple(float(x) for x in kd)),
    )


def permuted_spec(spec: PolicySpec, joint_order) -> PolicySpec:
    """The same spec in another joint order (default angles and gains moved along)."""
    new = PolicySpec(joint_order=tuple(joint_order), default_angles=spec.default_angles[:N_LEG],
                     pd=spec.pd, observation=spec.observation, action=spec.action)  # validates the order
    src = {n: i for i, n in enumerate(spec.joint_order)}
    idx = np.array([src[n] for n in new.joint_order])
    leg_src = {n: k for k, n in enumerate(np.asarray(spec.joint_order)[spec.leg_slots])}
    leg_idx = [leg_src[n] for n in np.asarray(new.joint_order)[new.leg_slots]]
    return PolicySpec(
        joint_order=new.joint_order,
        default_angles=tuple(spec.default_angles[k] for k in leg_idx),
        observation=spec.observation, action=spec.action,
        pd=PDSpec(kp=tuple(spec.pd.kp[i] for i in idx), kd=tuple(spec.pd.kd[i] for i in idx)),
    )


# --------------------------------------------------------------------------- TOML


def spec_to_dict(spec: PolicySpec) -> dict:
    d = asdict(spec)
    d["joint_order"] = list(spec.joint_order)
    return d


def spec_from_dict(d: dict) -> PolicySpec:
    """PolicySpec from the TOML tables; unknown keys are refused (a typo never falls back)."""
    if not isinstance(d, dict):
        raise ParamsError("the spec must be a table")
    d = dict(d)
    tables = {"observation": ObservationSpec, "action": ActionSpec, "pd": PDSpec}
    known = {"joint_order", "default_angles", "obs_dim", "action_dim", *tables}
    extra = sorted(set(d) - known)
    if extra:
        raise ParamsError(f"unknown key {extra[0]!r} (known: {', '.join(sorted(known))})")
    for key in ("joint_order", "default_angles"):
        if key not in d:
            raise ParamsError(f"missing {key!r}")
    for key, cls in tables.items():
        sub = d.get(key, {})
        if not isinstance(sub, dict):
            raise ParamsError(f"[{key}] must be a table")
        names = set(cls.__dataclass_fields__)
        bad = sorted(set(sub) - names)
        if bad:
            raise ParamsError(f"[{key}]: unknown key {bad[0]!r} (known: {', '.join(sorted(names))})")
        try:
            d[key] = cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in sub.items()})
        except TypeError as exc:
            raise ParamsError(f"[{key}]: {exc}") from None
    if not isinstance(d["joint_order"], (list, tuple)) or not isinstance(d["default_angles"], (list, tuple)):
        raise ParamsError("joint_order and default_angles must be lists")
    try:
        return PolicySpec(joint_order=tuple(d["joint_order"]), default_angles=tuple(d["default_angles"]),
                          **{k: v for k, v in d.items() if k not in ("joint_order", "default_angles")})
    except TypeError as exc:
        raise ParamsError(str(exc)) from None


def load_spec(path) -> PolicySpec:
    """Read a spec TOML; every problem is one ParamsError line naming the file."""
    d = read_toml(path, "policy spec")
    try:
        return spec_from_dict(d)
    except ParamsError as exc:
        raise ParamsError(f"{Path(path)}: {exc}") from None


def dump_spec(spec: PolicySpec, path) -> Path:
    path = Path(path)
    path.write_text("# Policy spec (controller/policy/spec.py): joint order, standing pose, scales, PD gains.\n"
                    + tomli_w.dumps(spec_to_dict(spec)))
    return path


def spec_for_policy(policy_path) -> Path:
    """The spec TOML of a policy file: same folder, same stem, .toml."""
    return Path(policy_path).with_suffix(".toml")
