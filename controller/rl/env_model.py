"""The training env's robot (controller/rl/env.py): our Go2-W (or any Go2-W MJCF) with the firmware
PD in MuJoCo's own actuators and contact sensors, and the batched measurement of its state."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from controller.params import Params
from controller.rl.env_config import EnvConfig
from controller.plants.mujoco_go2w import tire_overrides
from controller.robot import go2w_model as gm
from controller.robot.legs import N_JOINT, N_LEG, LegGeometry

# MuJoCo state specs: a whole env's physics state (saved, restored), and the inputs a rollout sets.
STATE_FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS.value
STATE_CONTROL = mujoco.mjtState.mjSTATE_CTRL.value | mujoco.mjtState.mjSTATE_XFRC_APPLIED.value


# --------------------------------------------------------------------------- the robot model


@dataclass(frozen=True)
class RobotModel:
    """The base MjModel (PD actuators, contact and torque sensors) and its index maps (SDK order)."""

    model: mujoco.MjModel
    act: np.ndarray  # actuator ids
    gear: np.ndarray
    qadr: np.ndarray
    vadr: np.ndarray
    base_q: int  # free joint qpos address
    base_v: int  # free joint dof address
    trunk: int  # body id
    tau_max: np.ndarray
    geometry: LegGeometry
    tire_geoms: np.ndarray
    floor: tuple[int, ...]
    wheel_sensor: np.ndarray  # (4,) sensordata address of each tire's [found, fx, fy, fz]
    body_sensor: np.ndarray  # (k,) sensordata address of each non-tire body's contact count
    tau_sensor: np.ndarray  # (16,) sensordata address of each actuator's force


def _contact_sensor(spec: mujoco.MjSpec, name: str, body: str, data_bits: int) -> None:
    s = spec.add_sensor()
    s.name, s.type = name, mujoco.mjtSensor.mjSENS_CONTACT
    s.objtype, s.objname = mujoco.mjtObj.mjOBJ_BODY, body
    s.reftype, s.refname = mujoco.mjtObj.mjOBJ_BODY, "world"  # the floor: geoms of the world body
    s.intprm[0], s.intprm[1], s.intprm[2] = data_bits, 3, 1  # data, reduce = net force, num = 1


def set_pd_gains(model: mujoco.MjModel, robot: RobotModel, kp, kd) -> None:
    """The firmware PD (eq. PD) as the 16 actuators' gain and bias (SDK-order gains). With gear g
    the actuator length is g q and the joint torque g F, hence the 1/g and 1/g^2."""
    a, g = robot.act, robot.gear
    kp, kd = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
    kp = np.where(np.arange(N_JOINT) < N_LEG, kp, 0.0)  # wheels: velocity control, no Kp
    gain = np.where(np.arange(N_JOINT) < N_LEG, kp, kd) / g  # ctrl: q_d (legs), qd_d (wheels)
    model.actuator_gainprm[a, 0] = gain
    model.actuator_biasprm[a, 0] = 0.0
    model.actuator_biasprm[a, 1] = -kp / g**2
    model.actuator_biasprm[a, 2] = -kd / g**2


def build_robot_model(params: Params, config: EnvConfig) -> RobotModel:
    """Our MJCF (config.model_path None) or the Go2-W MJCF at model_path, with the plant's tire
    contact options, config.physics_dt, PD actuators and the env's sensors. Raises ModelError."""
    path = config.robot_model
    try:
        if path is None:
            spec = mujoco.MjSpec.from_string(gm.scene_mjcf(params.go2w))
        else:
            spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise gm.ModelError(f"model {path or 'ours'} does not load: {' '.join(str(exc).split())}") from None
    for s in list(spec.sensors):  # the model's own sensors (IMU...) would cost time at every physics step
        spec.delete(s)
    for mat in spec.materials:  # textures are looks only, and each env's model copy would carry them (~1 MB)
        mat.textures = [""] * len(mat.textures)
    for t in list(spec.textures):
        spec.delete(t)
    m0 = spec.compile()
    wheel_bodies = [int(m0.jnt_bodyid[j]) for j in gm.wheel_joint_ids(m0)]
    free = np.flatnonzero(m0.jnt_type == mujoco.mjtJoint.mjJNT_FREE)
    if len(free) != 1:
        raise gm.ModelError(f"expected one free joint (the trunk), found {len(free)}")
    trunk = int(m0.jnt_bodyid[free[0]])
    collides = (m0.geom_contype != 0) | (m0.geom_conaffinity != 0)
    bodies = [b for b in range(1, m0.nbody) if m0.body_rootid[b] == m0.body_rootid[trunk] and b not in wheel_bodies
              and np.any(collides & (m0.geom_bodyid == b))]
    for b in wheel_bodies + bodies:  # sensors name their bodies
        if not spec.bodies[b].name:
            spec.bodies[b].name = f"rl_body_{b}"
    for k, b in enumerate(wheel_bodies):
        _contact_sensor(spec, f"rl_tire_{k}", spec.bodies[b].name, 1 | 2)  # found, force
    for b in bodies:
        _contact_sensor(spec, f"rl_body_{b}", spec.bodies[b].name, 1)  # found
    for name in gm.ACTUATOR_NAMES:
        s = spec.add_sensor()
        s.name, s.type = f"rl_tau_{name}", mujoco.mjtSensor.mjSENS_ACTUATORFRC
        s.objtype, s.objname = mujoco.mjtObj.mjOBJ_ACTUATOR, name
    m = spec.compile()
    m.opt.timestep = config.physics_dt
    if config.integrator:
        m.opt.integrator = getattr(mujoco.mjtIntegrator, f"mjINT_{config.integrator.upper()}")
    if config.cone:
        m.opt.cone = getattr(mujoco.mjtCone, f"mjCONE_{config.cone.upper()}")
    tire_overrides(m, params.mujoco)  # the plant's own: the env's robot is the plant's
    tau_max = gm.torque_limits(m)  # before the actuators turn into PDs (their ctrlrange goes)
    act = gm.actuator_ids(m)
    gear = m.actuator_gear[act, 0].copy()
    m.actuator_dyntype[act] = mujoco.mjtDyn.mjDYN_NONE
    m.actuator_gaintype[act] = mujoco.mjtGain.mjGAIN_FIXED
    m.actuator_biastype[act] = mujoco.mjtBias.mjBIAS_AFFINE
    m.actuator_ctrllimited[act] = 0
    m.actuator_forcelimited[act] = 1
    m.actuator_forcerange[act] = np.stack([-tau_max, tau_max], 1) / np.abs(gear)[:, None]
    world = m.geom_bodyid == 0
    floor = tuple(int(g) for g in np.flatnonzero(world & ((m.geom_contype != 0) | (m.geom_conaffinity != 0))))
    if not floor:
        raise gm.ModelError("the model has no floor (no colliding geom on the world body): use a scene MJCF")
    sid = lambda name: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, name)])  # noqa: E731
    robot = RobotModel(
        model=m, act=act, gear=gear, qadr=gm.joint_qpos_ids(m), vadr=gm.joint_dof_ids(m),
        base_q=gm.free_joint_qpos_id(m), base_v=int(m.jnt_dofadr[free[0]]), trunk=trunk, tau_max=tau_max,
        geometry=LegGeometry.from_model(m, params.go2w.stance),
        tire_geoms=np.array([g for gs in gm.wheel_geom_ids(m) for g in gs], dtype=int), floor=floor,
        wheel_sensor=np.array([sid(f"rl_tire_{k}") for k in range(4)]),
        body_sensor=np.array([sid(f"rl_body_{b}") for b in bodies], dtype=int),
        tau_sensor=np.array([sid(f"rl_tau_{n}") for n in gm.ACTUATOR_NAMES]))
    return robot


# --------------------------------------------------------------------------- batched kinematics


@dataclass(frozen=True)
class Measurement:
    """What the env measures of B robots (rows), from their MuJoCo states."""

    pos: np.ndarray  # (B, 3) trunk origin, world
    v_world: np.ndarray  # (B, 3)
    lin_vel_b: np.ndarray  # (B, 3) trunk frame
    ang_vel_b: np.ndarray  # (B, 3) trunk frame
    gravity_b: np.ndarray  # (B, 3) unit gravity direction, trunk frame
    roll: np.ndarray
    pitch: np.ndarray
    z: np.ndarray  # (B, 8) the MPC's state, as pose.trunk_state gives it (psi continuous)
    q: np.ndarray  # (B, 16) SDK order
    qd: np.ndarray


def measure(state: np.ndarray, robot: RobotModel, psi_prev: np.ndarray) -> Measurement:
    """Batched controller.plants.pose.trunk_state (z) plus body-frame velocities and gravity."""
    nq = robot.model.nq
    qpos, qvel = state[:, 1:1 + nq], state[:, 1 + nq:1 + nq + robot.model.nv]  # FULLPHYSICS: time, qpos, qvel, ...
    b, dv = robot.base_q, robot.base_v
    w, x, y, zq = (qpos[:, b + 3 + k] for k in range(4))
    rot = np.stack([
        np.stack([1 - 2 * (y * y + zq * zq), 2 * (x * y - w * zq), 2 * (x * zq + w * y)], -1),
        np.stack([2 * (x * y + w * zq), 1 - 2 * (x * x + zq * zq), 2 * (y * zq - w * x)], -1),
        np.stack([2 * (x * zq - w * y), 2 * (y * zq + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)  # body -> world
    v_world = qvel[:, dv:dv + 3]  # a free joint's linear velocity is in the world frame ...
    omega = qvel[:, dv + 3:dv + 6]  # ... its angular velocity in the body frame
    roll = np.arctan2(2 * (w * x + y * zq), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - zq * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * zq + x * y), 1 - 2 * (y * y + zq * zq))
    psi = psi_prev + (yaw - psi_prev + math.pi) % (2 * math.pi) - math.pi
    sr, cr, cp = np.sin(roll), np.cos(roll), np.maximum(np.cos(pitch), 1e-6)
    psi_dot = (omega[:, 1] * sr + omega[:, 2] * cr) / cp
    theta_dot = omega[:, 0] + (omega[:, 1] * sr + omega[:, 2] * cr) * np.tan(pitch)
    v_long = np.cos(yaw) * v_world[:, 0] + np.sin(yaw) * v_world[:, 1]
    v_lat = -np.sin(yaw) * v_world[:, 0] + np.cos(yaw) * v_world[:, 1]
    beta = np.where(np.hypot(v_long, v_lat) > 0.05, np.arctan2(v_lat, v_long), 0.0)
    z = np.stack([qpos[:, b], qpos[:, b + 1], psi, psi_dot, roll, theta_dot, v_long, beta], 1)
    return Measurement(pos=qpos[:, b:b + 3].copy(), v_world=v_world.copy(),
                       lin_vel_b=np.einsum("bji,bj->bi", rot, v_world), ang_vel_b=omega.copy(),
                       gravity_b=-rot[:, 2, :], roll=roll, pitch=pitch, z=z,
                       q=qpos[:, robot.qadr], qd=qvel[:, robot.vadr])


def initial_state(model: mujoco.MjModel, data: mujoco.MjData, robot: RobotModel, q_legs: np.ndarray,
                  yaw: float, v0: float, penetration: float) -> np.ndarray:
    """FULLPHYSICS state: level trunk heading `yaw`, legs at q_legs (SDK), tires `penetration`
    into the floor, moving forward at v0 with the wheels rolling at that speed (as the plant's reset)."""
    mujoco.mj_resetData(model, data)
    b, dv, geom = robot.base_q, robot.base_v, robot.geometry
    data.qpos[robot.qadr[:N_LEG]] = q_legs
    data.qpos[robot.qadr[N_LEG:]] = 0.0
    data.qpos[b:b + 7] = (0.0, 0.0, 1.0, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    mujoco.mj_kinematics(model, data)
    gap = min(mujoco.mj_geomDistance(model, data, int(g), f, 2.0, None) for g in robot.tire_geoms for f in robot.floor)
    data.qpos[b + 2] -= gap + penetration
    data.qvel[dv:dv + 3] = (v0 * math.cos(yaw), v0 * math.sin(yaw), 0.0)
    data.qvel[robot.vadr[N_LEG:]] = np.asarray(geom.wheel_sign) * v0 / geom.wheel_radius
    out = np.empty(mujoco.mj_stateSize(model, STATE_FULL))
    mujoco.mj_getState(model, data, out, STATE_FULL)
    return out
