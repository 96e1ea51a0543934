"""Our own Unitree Go2-W as MJCF text, generated from typed parameters (`Go2WModelParams`).

`go2w_mjcf(params)` writes the robot: a trunk on a free joint, four legs of hip (abduction,
about x), thigh and calf (about y) hinges, and a continuous wheel hinge at each calf's end;
primitive shapes only. Numbers come from `Go2WModelParams` (sources are noted there). The 16
torque motors use the Unitree SDK order and names (FR, FL, RR, RL x hip/thigh/calf, then the
wheels), the joints are the motors' names plus `_joint`, and the trunk and wheel bodies are
named `base_link` and `<leg>_wheel_link`, so code written for Unitree's model runs on ours and
back. The PD runs in our code, as on the robot's firmware.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

from controller.params import Go2WModelParams
from controller.robot.names import ACTUATOR_NAMES, LEGS, TRUNK_BODY

# Collision bits: every robot geom touches the world (bit 0); with self-collision the robot's
# geoms also touch each other (bit 1). MuJoCo never collides a body with its parent.
_ROBOT_CONTYPE = 2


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
