"""Our Go2-W in a Viser scene, built once from the MJCF's primitives and posed from telemetry.

`RobotView(scene)` adds one Viser frame per MuJoCo body (the kinematic tree as scene-tree
names: /robot/base_link/FR_hip/FR_thigh/FR_calf/FR_wheel_link) and the body's geoms under
it (box, sphere, cylinder, capsule; the model's material colors), then `pose(x, y, psi,
theta, wheel_angle)` runs MuJoCo's forward kinematics for the legs at the stance with the
lean (the model-based low level's asymmetric leg IK for the roll theta) and sends only the
frames whose local pose changed: the root every frame, the wheels while they spin, the
thighs and calves when the lean changes. Geometry is never re-sent.

The plants report x, y, psi, theta (no pitch, no ride height): the trunk height is set so
the lowest tire touches z = 0, which is where the real robot's tires are.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from controller.robot.legs import LegGeometry, lean_leg_angles
from controller.robot import go2w_model as gm

_EPS = 1e-5  # local pose change below which a frame is not re-sent


def _rgb(rgba) -> tuple[int, int, int]:
    return tuple(int(round(255 * float(c))) for c in rgba[:3])  # type: ignore[return-value]


def quat_yaw_roll(psi: float, theta: float) -> np.ndarray:
    """wxyz of R_z(psi) R_x(theta) (ZYX Euler angles with zero pitch)."""
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    cr, sr = math.cos(theta / 2), math.sin(theta / 2)
    return np.array([cy * cr, cy * sr, sy * sr, sy * cr])


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, v, q)
    return out


class RobotView:
    """The robot's Viser nodes and the kinematics that pose them."""

    def __init__(self, scene, root: str = "/robot", model: mujoco.MjModel | None = None):
        self.scene = scene
        self.root = root.rstrip("/")
        self.model = model if model is not None else mujoco.MjModel.from_xml_string(gm.go2w_mjcf())
        self.data = mujoco.MjData(self.model)
        self.geom = LegGeometry.from_model(self.model)
        self._base_q = gm.free_joint_qpos_id(self.model)
        self._qadr = gm.joint_qpos_ids(self.model)
        self._wheel_bodies = [self.model.jnt_bodyid[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, f"{leg}_wheel_joint")]
                              for leg in gm.LEGS]
        self._trunk = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, gm.TRUNK_BODY)
        self.paths: dict[int, str] = {}
        self.frames: dict[int, object] = {}
        self._sent: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.updates = 0  # pose() calls that sent the root pose
        self.node_updates = 0  # frame property writes, all frames
        self.wheel_contacts = np.zeros((4, 3))  # world positions of the tire contact points
        self._build()

    # --- building ---------------------------------------------------------------------------

    def _path(self, b: int) -> str:
        if b in self.paths:
            return self.paths[b]
        parent = int(self.model.body_parentid[b])
        base = self.root if parent == 0 else self._path(parent)
        self.paths[b] = f"{base}/{self.model.body(b).name or f'body{b}'}"
        return self.paths[b]

    def _build(self) -> None:
        m, scene = self.model, self.scene
        self.frames[0] = scene.add_frame(self.root, show_axes=False)
        for b in range(1, m.nbody):
            self.frames[b] = scene.add_frame(self._path(b), show_axes=False)
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if b == 0:
                continue
            mat = int(m.geom_matid[g])
            color = _rgb(m.mat_rgba[mat] if mat >= 0 else m.geom_rgba[g])
            name = f"{self._path(b)}/{m.geom(g).name or f'geom{g}'}"
            # int(): MuJoCo 4's mjtGeom does not compare equal to numpy ints inside `in (...)`.
            pos, quat, size, kind = m.geom_pos[g], m.geom_quat[g], m.geom_size[g], int(m.geom_type[g])
            common = dict(position=tuple(pos), wxyz=tuple(quat))
            box, sphere = int(mujoco.mjtGeom.mjGEOM_BOX), int(mujoco.mjtGeom.mjGEOM_SPHERE)
            cylinder, capsule = int(mujoco.mjtGeom.mjGEOM_CYLINDER), int(mujoco.mjtGeom.mjGEOM_CAPSULE)
            if kind == box:
                scene.add_box(name, color=color, dimensions=tuple(2 * size), **common)
            elif kind == sphere:
                scene.add_icosphere(name, radius=float(size[0]), color=color, subdivisions=2, **common)
            elif kind in (cylinder, capsule):
                scene.add_cylinder(name, radius=float(size[0]), height=float(2 * size[1]), color=color,
                                   radial_segments=24, **common)
                if kind == capsule:
                    for k, z in (("a", size[1]), ("b", -size[1])):
                        scene.add_icosphere(f"{name}/{k}", radius=float(size[0]), color=color, subdivisions=1,
                                            position=(0.0, 0.0, float(z)))
        # A light stripe on each tire's outer face, so the wheel's spin is visible.
        r = self.geom.wheel_radius
        for leg, b in zip(gm.LEGS, self._wheel_bodies):
            side = 1.0 if leg[1] == "L" else -1.0
            g = next(g for g in range(m.ngeom) if m.geom_bodyid[g] == b)
            face_y = float(m.geom_pos[g][1]) + side * (float(m.geom_size[g][1]) + 0.002)
            scene.add_box(f"{self._path(b)}/spoke", color=(235, 200, 40), dimensions=(0.012, 0.004, 1.6 * r),
                          position=(0.0, face_y, 0.0))

    # --- posing -----------------------------------------------------------------------------

    def kinematics(self, theta: float, wheel_angle: float) -> float:
        """Legs leaned for roll theta, wheels at wheel_angle; the trunk height [m] putting the
        lowest tire on the floor. Leaves world poses (yaw 0, base over the origin) in self.data."""
        d = self.data
        q_legs = lean_leg_angles(float(theta), self.geom)
        d.qpos[:] = 0.0
        d.qpos[self._base_q + 3:self._base_q + 7] = quat_yaw_roll(0.0, float(theta))
        d.qpos[self._qadr[:gm.N_LEG_JOINTS]] = q_legs
        d.qpos[self._qadr[gm.N_LEG_JOINTS:]] = wheel_angle * np.asarray(self.geom.wheel_sign)
        mujoco.mj_kinematics(self.model, d)
        lowest = min(float(d.xpos[b, 2]) for b in self._wheel_bodies) - self.geom.wheel_radius
        return -lowest

    def _local(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        d = self.data
        parent = int(self.model.body_parentid[b])
        qp_inv = np.empty(4)
        mujoco.mju_negQuat(qp_inv, d.xquat[parent])
        pos = _rotate(qp_inv, d.xpos[b] - d.xpos[parent])
        return pos, _quat_mul(qp_inv, d.xquat[b])

    def pose(self, x: float, y: float, psi: float, theta: float, wheel_angle: float = 0.0) -> None:
        """Pose the robot: base (x, y, psi), trunk roll theta with the legs leaned, wheel angle."""
        z = self.kinematics(theta, wheel_angle)
        q_yaw = quat_yaw_roll(float(psi), 0.0)
        d = self.data
        # The trunk: world pose = yaw * (roll pose computed at the origin), lifted by z.
        trunk_pos = _rotate(q_yaw, d.xpos[self._trunk]) + np.array([x, y, z])
        trunk_quat = _quat_mul(q_yaw, d.xquat[self._trunk])
        for k, b in enumerate(self._wheel_bodies):
            c = _rotate(q_yaw, d.xpos[b]) + np.array([x, y, z])
            self.wheel_contacts[k] = (c[0], c[1], 0.0)
        self._send(self._trunk, trunk_pos, trunk_quat, force=True)
        for b in range(1, self.model.nbody):
            if b != self._trunk:
                self._send(b, *self._local(b))
        self.updates += 1

    def _send(self, b: int, pos: np.ndarray, quat: np.ndarray, force: bool = False) -> None:
        last = self._sent.get(b)
        frame = self.frames[b]
        if force or last is None or np.max(np.abs(last[0] - pos)) > _EPS:
            frame.position = tuple(float(v) for v in pos)
            self.node_updates += 1
        if force or last is None or np.max(np.abs(last[1] - quat)) > _EPS:
            frame.wxyz = tuple(float(v) for v in quat)
            self.node_updates += 1
        self._sent[b] = (pos.copy(), quat.copy())

    @property
    def trunk_name(self) -> str:
        return self.paths[self._trunk]

    @property
    def mass_kg(self) -> float:
        return float(np.sum(self.model.body_mass))
