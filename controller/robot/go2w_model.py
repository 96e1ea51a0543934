"""Our Go2-W model as a file and compiled, and the names of any Go2-W model as indices.

`load_model()` compiles our generated MJCF (`controller.robot.mjcf`), `load_model(path)` any
Go2-W MJCF file. The name helpers (`actuator_ids`, `joint_qpos_ids`, `joint_dof_ids`,
`wheel_geom_ids`) work on any Go2-W model that uses the SDK's names, ours or Unitree's, and so
do the measurements (`wheel_normal_forces`, `total_mass`; at the stance: `controller.robot.stance`).
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from pathlib import Path

import mujoco
import numpy as np

from controller.params import Go2WModelParams
from controller.robot.mjcf import go2w_mjcf, scene_mjcf
from controller.robot.names import (  # noqa: F401 - importable here
    ACTUATOR_NAMES,
    JOINT_NAMES,
    LEG_JOINTS,
    LEGS,
    N_LEG_JOINTS,
    TRUNK_BODY,
)


class ModelError(ValueError):
    """An MJCF that cannot be read or compiled, or a model without the Go2-W's names."""


# --------------------------------------------------------------------------- files, loading


def _cache_dir() -> Path:
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "rollrace" / "models"
    try:
        base.mkdir(parents=True, exist_ok=True)
        if os.access(base, os.W_OK):
            return base
    except OSError:
        pass
    fallback = Path(tempfile.gettempdir()) / "rollrace-models"
    fallback.mkdir(parents=True, exist_ok=True)
    return fallback


def write_model(path: str | Path, params: Go2WModelParams = Go2WModelParams(), scene: bool = True) -> Path:
    """Write our MJCF (with floor and light when `scene`) to `path`, atomically."""
    p = Path(path)
    text = scene_mjcf(params) if scene else go2w_mjcf(params)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, p)
    return p


def default_model_path(params: Go2WModelParams = Go2WModelParams()) -> Path:
    """Our flat-floor scene as a file in the cache, written on first use, keyed by its text."""
    key = hashlib.sha256(scene_mjcf(params).encode()).hexdigest()[:16]
    path = _cache_dir() / f"go2w_scene_{key}.xml"
    if not path.exists():
        write_model(path, params, scene=True)
    return path


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


def load_model(path: str | Path | None = None, params: Go2WModelParams = Go2WModelParams()) -> mujoco.MjModel:
    """Our scene (path None) or the MJCF file at `path`, compiled. Raises ModelError."""
    if path is None:
        try:
            return mujoco.MjModel.from_xml_string(scene_mjcf(params))
        except ValueError as exc:  # bad params (e.g. a non-positive-definite inertia)
            raise ModelError(f"our Go2-W model does not compile: {_one_line(exc)}") from None
    p = Path(path)
    if not p.exists():
        raise ModelError(f"model file not found: {p}")
    if p.is_dir():
        raise ModelError(f"model path is a directory: {p}")
    try:
        return mujoco.MjModel.from_xml_path(str(p))
    except ValueError as exc:
        raise ModelError(f"model file {p} is not a valid MJCF: {_one_line(exc)}") from None

# --------------------------------------------------------------------------- names -> indices


def _ids(model: mujoco.MjModel, obj: mujoco.mjtObj, names: tuple[str, ...], what: str) -> np.ndarray:
    ids = np.array([mujoco.mj_name2id(model, obj, n) for n in names], dtype=int)
    missing = [n for n, i in zip(names, ids) if i < 0]
    if missing:
        shown = ", ".join(missing[:3]) + (f" (and {len(missing) - 3} more)" if len(missing) > 3 else "")
        raise ModelError(f"not a Go2-W model: no {what} named {shown}")
    return ids


def actuator_ids(model: mujoco.MjModel) -> np.ndarray:
    """Actuator indices of the 16 SDK motors, in SDK order (12 leg joints, then 4 wheels)."""
    return _ids(model, mujoco.mjtObj.mjOBJ_ACTUATOR, ACTUATOR_NAMES, "actuator")


def _joint_ids(model: mujoco.MjModel) -> np.ndarray:
    return _ids(model, mujoco.mjtObj.mjOBJ_JOINT, JOINT_NAMES, "joint")


def torque_limits(model: mujoco.MjModel) -> np.ndarray:
    """Each of the 16 actuators' torque limit [N m] (SDK order; inf where the model sets none)."""
    out = np.full(len(ACTUATOR_NAMES), np.inf)
    for i, a in enumerate(actuator_ids(model)):
        lims = []
        if model.actuator_ctrllimited[a]:
            lims.append(np.max(np.abs(model.actuator_ctrlrange[a])) * abs(model.actuator_gear[a, 0]))
        if model.actuator_forcelimited[a]:
            lims.append(np.max(np.abs(model.actuator_forcerange[a])))
        if lims:
            out[i] = min(lims)
    return out


def joint_qpos_ids(model: mujoco.MjModel) -> np.ndarray:
    """qpos addresses of the 16 SDK joints, in SDK order."""
    return model.jnt_qposadr[_joint_ids(model)].astype(int)


def joint_dof_ids(model: mujoco.MjModel) -> np.ndarray:
    """qvel / dof addresses of the 16 SDK joints, in SDK order."""
    return model.jnt_dofadr[_joint_ids(model)].astype(int)


def free_joint_qpos_id(model: mujoco.MjModel) -> int:
    """qpos address of the trunk's free joint: position [adr:adr+3], quaternion [adr+3:adr+7]."""
    free = np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    if len(free) != 1:
        raise ModelError(f"expected one free joint (the trunk), found {len(free)}")
    return int(model.jnt_qposadr[free[0]])


def wheel_joint_ids(model: mujoco.MjModel) -> np.ndarray:
    """Joint indices of the four wheel hinges `<leg>_wheel_joint`, FR, FL, RR, RL."""
    return _ids(model, mujoco.mjtObj.mjOBJ_JOINT, tuple(f"{leg}_wheel_joint" for leg in LEGS), "joint")


def wheel_geom_ids(model: mujoco.MjModel) -> tuple[tuple[int, ...], ...]:
    """Per wheel (FR, FL, RR, RL): the ids of the collision geoms that touch the ground.

    They are the colliding geoms (contype or conaffinity set) of the body that carries
    `<leg>_wheel_joint`. Ours has one cylinder per wheel; Unitree's has two meshes per wheel,
    so always test membership (`geom in ids[k]`) and sum over them.
    """
    wheel_joints = wheel_joint_ids(model)
    collides = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    out = []
    for leg, j in zip(LEGS, wheel_joints):
        body = model.jnt_bodyid[j]
        geoms = tuple(int(g) for g in np.flatnonzero((model.geom_bodyid == body) & collides))
        if not geoms:
            raise ModelError(f"the {leg} wheel body has no collision geom")
        out.append(geoms)
    return tuple(out)


def wheel_normal_forces(model: mujoco.MjModel, data: mujoco.MjData,
                        geoms: tuple[tuple[int, ...], ...] | None = None) -> np.ndarray:
    """Contact normal force [N] on each wheel (FR, FL, RR, RL); 0 where a wheel is airborne."""
    geoms = wheel_geom_ids(model) if geoms is None else geoms
    owner = {g: k for k, gs in enumerate(geoms) for g in gs}
    out = np.zeros(len(geoms))
    wrench = np.zeros(6)
    for i in range(data.ncon):
        c = data.contact[i]
        k = owner.get(int(c.geom1), owner.get(int(c.geom2)))
        if k is None or c.efc_address < 0:
            continue
        mujoco.mj_contactForce(model, data, i, wrench)
        out[k] += wrench[0]  # the contact frame's first axis is the normal
    return out


def total_mass(model: mujoco.MjModel) -> float:
    return float(np.sum(model.body_mass))
