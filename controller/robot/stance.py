"""The Go2-W put at its stance and measured there: on any Go2-W model that uses the SDK's
names, ours or Unitree's (`settle_stance`, `standing_height`, the trunk's height and tilt)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from controller.params import Go2WModelParams, ModelBasedParams
from controller.robot.go2w_model import (
    actuator_ids,
    free_joint_qpos_id,
    joint_dof_ids,
    joint_qpos_ids,
    wheel_geom_ids,
    wheel_normal_forces,
)
from controller.robot.names import LEGS, N_LEG_JOINTS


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
