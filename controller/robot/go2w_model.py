"""Our own Unitree Go2-W MuJoCo model, generated from typed parameters, plus name helpers.

`go2w_mjcf(params)` writes the robot as MJCF text: a trunk on a free joint, four legs of
hip (abduction, about x), thigh and calf (about y) hinges, and a continuous wheel hinge at
each calf's end; primitive shapes only. Numbers come from `Go2WModelParams` (sources are
noted there). The 16 torque motors use the Unitree SDK order and names (FR, FL, RR, RL x
hip/thigh/calf, then the wheels), the joints are the motors' names plus `_joint`, and the
trunk and wheel bodies are named `base_link` and `<leg>_wheel_link`, so code written for
Unitree's model runs on ours and back. The PD runs in our code, as on the robot's firmware.

The name helpers (`actuator_ids`, `joint_qpos_ids`, `joint_dof_ids`, `wheel_geom_ids`) work
on any Go2-W model that uses those names, ours or Unitree's, and so do the measurements
(`settle_stance`, `standing_height`, `wheel_normal_forces`).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from controller.params import Go2WModelParams, ModelBasedParams

from controller.robot.names import ACTUATOR_NAMES, JOINT_NAMES, LEG_JOINTS, LEGS  # noqa: F401 - importable here
TRUNK_BODY = "base_link"
N_LEG_JOINTS = 12

# Collision bits: every robot geom touches the world (bit 0); with self-collision the robot's
# geoms also touch each other (bit 1). MuJoCo never collides a body with its parent.
_ROBOT_CONTYPE = 2


class ModelError(ValueError):
    """An MJCF that cannot be read or compiled, or a model without the Go2-W's names."""


# --------------------------------------------------------------------------- MJCF text


def _f(*values: float) -> str:
    return " ".join(f"{v + 0.0:.9g}" for v in values)  # + 0.0: no "-0"


def _leg_signs(leg: str) -> tuple[float, float]:
    """(front, left): +1/-1 each."""
    return (1.0 if leg[0] == "F" else -1.0), (1.0 if leg[1] == "L" else -1.0)


def _mirror_inertia(i6: tuple[float, ...], fx: float, sy: float) -> tuple[float, ...]:
    # (ixx, iyy, izz, ixy, ixz, iyz): reflecting x flips ixy, ixz; reflecting y flips ixy, iyz.
    ixx, iyy, izz, ixy, ixz, iyz = i6
    return ixx, iyy, izz, ixy * fx * sy, ixz * fx, iyz * sy


def _inertial(parent: ET.Element, mass: float, com: tuple[float, ...], i6: tuple[float, ...]) -> None:
    ET.SubElement(parent, "inertial", pos=_f(*com), mass=_f(mass), fullinertia=_f(*i6))


def stance_base_height(params: Go2WModelParams = Go2WModelParams()) -> float:
    """Trunk origin height [m] with every leg at the stance and the tires just on the floor.

    Hip, thigh and calf joints lie in the trunk's plane z = 0; with zero abduction the leg
    is planar: z_axle = -(L_thigh cos(q_thigh) + L_calf cos(q_thigh + q_calf)).
    """
    _, q_thigh, q_calf = params.stance
    return (params.thigh_length_m * math.cos(q_thigh) + params.calf_length_m * math.cos(q_thigh + q_calf)
            + params.wheel_radius_m)


def _leg(trunk: ET.Element, leg: str, p: Go2WModelParams) -> None:
    fx, sy = _leg_signs(leg)
    hip = ET.SubElement(trunk, "body", name=f"{leg}_hip", pos=_f(fx * p.hip_offset_m[0], sy * p.hip_offset_m[1], 0))
    cx, cy, cz = p.hip_com_m
    _inertial(hip, p.hip_mass_kg, (fx * cx, sy * cy, cz), _mirror_inertia(p.hip_inertia, fx, sy))
    ET.SubElement(hip, "joint", name=f"{leg}_hip_joint", axis="1 0 0", range=_f(*p.hip_range))
    r, half, out = p.hip_cylinder_m
    ET.SubElement(hip, "geom", name=f"{leg}_hip_motor", type="cylinder", size=_f(r),
                  fromto=_f(0, sy * (out - half), 0, 0, sy * (out + half), 0), material="motor")

    thigh = ET.SubElement(hip, "body", name=f"{leg}_thigh", pos=_f(0, sy * p.thigh_offset_y_m, 0))
    cx, cy, cz = p.thigh_com_m
    _inertial(thigh, p.thigh_mass_kg, (cx, sy * cy, cz), _mirror_inertia(p.thigh_inertia, 1.0, sy))
    thigh_range = p.front_thigh_range if fx > 0 else p.rear_thigh_range
    ET.SubElement(thigh, "joint", name=f"{leg}_thigh_joint", axis="0 1 0", range=_f(*thigh_range))
    ET.SubElement(thigh, "geom", name=f"{leg}_thigh", type="capsule", size=_f(p.thigh_radius_m),
                  fromto=_f(0, 0, 0, 0, 0, -p.thigh_length_m), material="link")

    calf = ET.SubElement(thigh, "body", name=f"{leg}_calf", pos=_f(0, 0, -p.thigh_length_m))
    cx, cy, cz = p.calf_com_m
    _inertial(calf, p.calf_mass_kg, (cx, sy * cy, cz), _mirror_inertia(p.calf_inertia, 1.0, sy))
    ET.SubElement(calf, "joint", name=f"{leg}_calf_joint", axis="0 1 0", range=_f(*p.calf_range))
    ET.SubElement(calf, "geom", name=f"{leg}_calf", type="capsule", size=_f(p.calf_radius_m),
                  fromto=_f(0, 0, 0, 0, 0, -p.calf_collision_length_m), material="link")

    wheel = ET.SubElement(calf, "body", name=f"{leg}_wheel_link", pos=_f(0, 0, -p.calf_length_m))
    cx, cy, cz = p.wheel_com_m
    _inertial(wheel, p.wheel_mass_kg, (cx, sy * cy, cz), _mirror_inertia(p.wheel_inertia, 1.0, sy))
    ET.SubElement(wheel, "joint", name=f"{leg}_wheel_joint", axis="0 1 0")  # continuous: no range
    half_w = p.wheel_width_m / 2
    ET.SubElement(wheel, "geom", name=f"{leg}_wheel", type="cylinder",
                  size=_f(p.wheel_radius_m), material="tire", attrib={"class": "tire"},
                  fromto=_f(0, sy * (p.wheel_offset_y_m - half_w), 0, 0, sy * (p.wheel_offset_y_m + half_w), 0))


def _robot(root: ET.Element, p: Go2WModelParams) -> None:
    """Defaults, materials, bodies, actuators, sensors and the stance keyframe into `root`."""
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", cone=p.cone, impratio=_f(p.impratio))

    default = ET.SubElement(ET.SubElement(root, "default"), "default", attrib={"class": "go2w"})
    ET.SubElement(default, "joint", damping=_f(p.joint_damping), armature=_f(p.joint_armature),
                  frictionloss=_f(p.joint_frictionloss))
    conaffinity = 1 | (_ROBOT_CONTYPE if p.self_collision else 0)
    ET.SubElement(default, "geom", contype=str(_ROBOT_CONTYPE), conaffinity=str(conaffinity), condim="3")
    tire = ET.SubElement(default, "default", attrib={"class": "tire"})
    # priority 1: the tire's friction wins over the floor's in every wheel contact.
    ET.SubElement(tire, "geom", condim=str(p.wheel_condim), friction=_f(*p.wheel_friction), priority="1")

    asset = ET.SubElement(root, "asset")
    for name, rgba in (("shell", "0.85 0.86 0.88 1"), ("motor", "0.25 0.25 0.28 1"),
                       ("link", "0.65 0.67 0.72 1"), ("tire", "0.08 0.08 0.08 1")):
        ET.SubElement(asset, "material", name=name, rgba=rgba)

    world = ET.SubElement(root, "worldbody")
    # Default pose (qpos0): straight legs, tires above the floor; use the `stance` keyframe.
    z0 = p.thigh_length_m + p.calf_length_m + p.wheel_radius_m + 0.02
    trunk = ET.SubElement(world, "body", name=TRUNK_BODY, pos=_f(0, 0, z0), childclass="go2w")
    _inertial(trunk, p.trunk_mass_kg, p.trunk_com_m, p.trunk_inertia)
    ET.SubElement(trunk, "freejoint")
    ET.SubElement(trunk, "geom", name="trunk", type="box", size=_f(*p.trunk_half_size_m), material="shell")
    hx, hy, hz, hr = p.head_sphere_m
    ET.SubElement(trunk, "geom", name="head", type="sphere", size=_f(hr), pos=_f(hx, hy, hz), material="shell")
    ET.SubElement(trunk, "site", name="imu", pos=_f(*p.imu_pos_m), size="0.01")
    for leg in LEGS:  # bodies in SDK order, so qpos is [free, FR(hip, thigh, calf, wheel), FL, RR, RL]
        _leg(trunk, leg, p)

    limits = {"hip": p.hip_torque_nm, "thigh": p.thigh_torque_nm, "calf": p.calf_torque_nm, "wheel": p.wheel_torque_nm}
    actuator = ET.SubElement(root, "actuator")
    for name in ACTUATOR_NAMES:
        lim = limits[name.split("_")[1]]
        ET.SubElement(actuator, "motor", name=name, joint=f"{name}_joint", ctrlrange=_f(-lim, lim))

    sensor = ET.SubElement(root, "sensor")  # IMU as on the robot (names as in Unitree's model)
    ET.SubElement(sensor, "framequat", name="imu_quat", objtype="site", objname="imu")
    ET.SubElement(sensor, "gyro", name="imu_gyro", site="imu")
    ET.SubElement(sensor, "accelerometer", name="imu_acc", site="imu")
    ET.SubElement(sensor, "framepos", name="frame_pos", objtype="site", objname="imu")
    ET.SubElement(sensor, "framelinvel", name="frame_vel", objtype="site", objname="imu")

    keyframe = ET.SubElement(root, "keyframe")
    legs_q = [q for _ in LEGS for q in (*p.stance, 0.0)]
    ET.SubElement(keyframe, "key", name="stance", qpos=_f(0, 0, stance_base_height(p), 1, 0, 0, 0, *legs_q))


def _text(root: ET.Element) -> str:
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def go2w_mjcf(params: Go2WModelParams = Go2WModelParams()) -> str:
    """The robot alone as MJCF text (no floor)."""
    root = ET.Element("mujoco", model="rollrace_go2w")
    _robot(root, params)
    return _text(root)


def scene_mjcf(params: Go2WModelParams = Go2WModelParams(), floor_friction: float = 1.0) -> str:
    """The robot on a flat floor with a light, as one self-contained MJCF text."""
    root = ET.Element("mujoco", model="rollrace_go2w_flat")
    _robot(root, params)
    visual = ET.Element("visual")
    ET.SubElement(visual, "headlight", diffuse="0.6 0.6 0.6", ambient="0.3 0.3 0.3", specular="0 0 0")
    ET.SubElement(visual, "global", azimuth="-140", elevation="-20")
    root.insert(2, visual)
    asset = root.find("asset")
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width="512", height="512",
                  rgb1="0.22 0.26 0.30", rgb2="0.16 0.19 0.22")
    ET.SubElement(asset, "material", name="floor", texture="grid", texrepeat="8 8", texuniform="true")
    world = root.find("worldbody")
    world.insert(0, ET.Element("geom", name="floor", type="plane", size="0 0 0.05", material="floor",
                               friction=_f(floor_friction, 0.005, 0.0001)))
    world.insert(0, ET.Element("light", name="sun", pos="0 0 3", dir="0 0 -1", directional="true"))
    return _text(root)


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


def wheel_geom_ids(model: mujoco.MjModel) -> tuple[tuple[int, ...], ...]:
    """Per wheel (FR, FL, RR, RL): the ids of the collision geoms that touch the ground.

    They are the colliding geoms (contype or conaffinity set) of the body that carries
    `<leg>_wheel_joint`. Ours has one cylinder per wheel; Unitree's has two meshes per wheel,
    so always test membership (`geom in ids[k]`) and sum over them.
    """
    wheel_joints = _ids(model, mujoco.mjtObj.mjOBJ_JOINT, tuple(f"{leg}_wheel_joint" for leg in LEGS), "joint")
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


# --------------------------------------------------------------------------- stance measurements


def stance_targets(stance: tuple[float, float, float] = Go2WModelParams().stance) -> np.ndarray:
    """12 leg joint targets in SDK order: (hip, thigh, calf) of FR, FL, RR, RL."""
    return np.tile(np.asarray(stance, dtype=float), len(LEGS))


def _wheel_radius_estimate(model: mujoco.MjModel, g: int) -> float:
    if model.geom_type[g] in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE,
                              mujoco.mjtGeom.mjGEOM_CAPSULE):
        return float(model.geom_size[g, 0])
    return float(np.max(model.geom_aabb[g, 3:]))  # meshes, boxes: a wheel's diameter is its largest extent


def reset_to_stance(model: mujoco.MjModel, data: mujoco.MjData,
                    stance: tuple[float, float, float] = Go2WModelParams().stance,
                    clearance_m: float = 0.002) -> None:
    """Level trunk at the origin, legs at `stance`, wheels at 0, lowest tire `clearance_m` up."""
    mujoco.mj_resetData(model, data)
    base = free_joint_qpos_id(model)
    qadr = joint_qpos_ids(model)
    data.qpos[base:base + 7] = (0, 0, 0, 1, 0, 0, 0)
    data.qpos[qadr[:N_LEG_JOINTS]] = stance_targets(stance)
    data.qpos[qadr[N_LEG_JOINTS:]] = 0.0
    mujoco.mj_kinematics(model, data)
    lowest = min(data.geom_xpos[g, 2] - _wheel_radius_estimate(model, g)
                 for gs in wheel_geom_ids(model) for g in gs)
    data.qpos[base + 2] = -lowest + clearance_m
    mujoco.mj_forward(model, data)


@dataclass
class StanceHold:
    """Joint PD holding the stance, wheels locked at their start angle (for measurements)."""

    model: mujoco.MjModel
    stance: tuple[float, float, float] = Go2WModelParams().stance
    kp: float = ModelBasedParams().kp_leg
    kd: float = ModelBasedParams().kd_leg

    def __post_init__(self) -> None:
        self.act = actuator_ids(self.model)
        self.qadr = joint_qpos_ids(self.model)
        self.vadr = joint_dof_ids(self.model)
        self.target = np.concatenate([stance_targets(self.stance), np.zeros(len(LEGS))])

    def lock_wheels_here(self, data: mujoco.MjData) -> None:
        self.target[N_LEG_JOINTS:] = data.qpos[self.qadr[N_LEG_JOINTS:]]

    def apply(self, data: mujoco.MjData) -> None:
        data.ctrl[self.act] = self.kp * (self.target - data.qpos[self.qadr]) - self.kd * data.qvel[self.vadr]


def settle_stance(model: mujoco.MjModel, seconds: float = 1.0,
                  stance: tuple[float, float, float] = Go2WModelParams().stance,
                  kp: float = ModelBasedParams().kp_leg, kd: float = ModelBasedParams().kd_leg) -> mujoco.MjData:
    """Drop the robot onto the floor at the stance and hold it there with the PD for `seconds`."""
    data = mujoco.MjData(model)
    reset_to_stance(model, data, stance)
    hold = StanceHold(model, stance, kp, kd)
    hold.lock_wheels_here(data)
    for _ in range(int(round(seconds / model.opt.timestep))):
        hold.apply(data)
        mujoco.mj_step(model, data)
    return data


def base_height(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Height of the trunk frame's origin [m]."""
    return float(data.qpos[free_joint_qpos_id(model) + 2])


def trunk_roll_pitch(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float]:
    """Roll and pitch [rad] of the trunk (ZYX Euler angles from the free joint's quaternion)."""
    adr = free_joint_qpos_id(model)
    w, x, y, z = data.qpos[adr + 3:adr + 7]
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    return roll, pitch


def standing_height(model: mujoco.MjModel, seconds: float = 1.0,
                    stance: tuple[float, float, float] = Go2WModelParams().stance) -> float | None:
    """Base height after settling at the stance; None when not all four wheels touch a floor."""
    data = settle_stance(model, seconds, stance)
    if not np.all(wheel_normal_forces(model, data) > 0):
        return None
    return base_height(model, data)


def total_mass(model: mujoco.MjModel) -> float:
    return float(np.sum(model.body_mass))
