"""The Go2-W's legs as the low level and the plants see them: joint order, geometry read off
a MuJoCo model, planar leg kinematics (FK/IK, lean by asymmetric leg extension), static loads,
skid-steer wheel speeds and the firmware's joint PD (tau = Kp (q_d - q) + Kd (qd_d - qd)).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.params import Params

LEGS = ("FR", "FL", "RR", "RL")  # SDK order
LEFT = np.array([False, True, False, True])  # per leg / wheel, SDK order
WARP = np.array([-1.0, 1.0, 1.0, -1.0])  # diagonal pattern: FL and RR down, FR and RL up
N_LEG = 12
N_JOINT = 16
HIP, THIGH, CALF = 0, 1, 2


@dataclass(frozen=True)
class JointTargets:
    """The low level's output for the firmware PD, SDK order (FR, FL, RR, RL x hip/thigh/calf, wheels).

    q_des: 12 leg positions [rad]; qd_des: 16 velocities (0 for the legs, wheel speeds
    [rad/s]); kp, kd: 16 gains (wheels: kp = 0, velocity control).
    """

    q_des: np.ndarray
    qd_des: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    def __post_init__(self) -> None:
        for name, n in (("q_des", N_LEG), ("qd_des", N_JOINT), ("kp", N_JOINT), ("kd", N_JOINT)):
            a = np.array(getattr(self, name), dtype=float)
            if a.shape != (n,):
                raise ValueError(f"JointTargets.{name} must have {n} entries, got shape {a.shape}")
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def wheel_speeds(self) -> np.ndarray:
        return self.qd_des[N_LEG:]


def pd_torques(q, qd, q_des, qd_des, kp, kd, tau_max) -> np.ndarray:
    """tau = Kp (q_d - q) + Kd (qd_d - qd), clipped to +-tau_max per actuator (eq. PD).

    All arrays per joint. q_des may be shorter than q (the 12 leg targets of JointTargets):
    the missing entries (wheels) get q_des = q, i.e. no position term.
    """
    q = np.asarray(q, dtype=float)
    q_des = np.asarray(q_des, dtype=float)
    if q_des.shape[0] < q.shape[0]:
        q_des = np.concatenate([q_des, q[q_des.shape[0]:]])
    tau = np.asarray(kp) * (q_des - q) + np.asarray(kd) * (np.asarray(qd_des) - np.asarray(qd))
    tau_max = np.asarray(tau_max, dtype=float)
    return np.clip(tau, -tau_max, tau_max)


# --------------------------------------------------------------------------- leg geometry


@dataclass(frozen=True)
class LegGeometry:
    """What the low level needs to know about the robot, read once off its MuJoCo model.

    Leg kinematics in the leg's sagittal plane (hip abduction 0): the axle sits at
    x = -(l1 sin q1 + l2 sin(q1 + q2)), z = -(l1 cos q1 + l2 cos(q1 + q2)) from the thigh joint.
    """

    thigh_length: float  # l1: thigh joint -> calf joint [m]
    calf_length: float  # l2: calf joint -> wheel axle [m]
    wheel_radius: float  # [m]
    wheel_y: tuple[float, float, float, float]  # tire mid-plane lateral positions, trunk frame [m]
    wheel_sign: tuple[float, float, float, float]  # +1: positive joint speed rolls the wheel forward
    stance: tuple[float, float, float]  # (hip, thigh, calf) [rad]
    leg_lower: tuple[float, ...]  # 12 joint range lower bounds, SDK order [rad]
    leg_upper: tuple[float, ...]
    mass: float  # total [kg]
    stance_height: float  # trunk origin above the floor at the stance [m]
    cg_height: float  # whole robot's center of mass above the floor at the stance [m]
    unsprung_mass: float = 0.0  # per leg, calf + wheel [kg]: carried below the knee
    g: float = 9.81

    @property
    def feet_width(self) -> float:
        """Lateral distance between the left and right tire contact lines [m]."""
        y = np.asarray(self.wheel_y)
        return float(np.mean(y[LEFT]) - np.mean(y[~LEFT]))

    @property
    def stance_axle(self) -> tuple[float, float]:
        """(x0, h0): axle fore-aft offset and depth below the thigh joint at the stance."""
        return leg_fk(self.stance[THIGH], self.stance[CALF], self.thigh_length, self.calf_length)

    @classmethod
    def from_model(cls, model, stance=None) -> "LegGeometry":
        """Measure a Go2-W MJCF (ours or Unitree's) at the stance pose."""
        import mujoco

        from controller.robot import go2w_model as gm
        from controller.robot.stance import reset_to_stance

        stance = tuple(stance) if stance is not None else tuple(Params().go2w.stance)
        data = mujoco.MjData(model)
        reset_to_stance(model, data, stance, clearance_m=0.0)
        names = gm.JOINT_NAMES
        jid = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names])
        anchor = data.xanchor[jid]  # world positions of the 16 joints
        l1 = float(np.mean([np.linalg.norm(anchor[3 * k + CALF] - anchor[3 * k + THIGH]) for k in range(4)]))
        l2 = float(np.mean([np.linalg.norm(anchor[N_LEG + k] - anchor[3 * k + CALF]) for k in range(4)]))
        base = gm.free_joint_qpos_id(model)
        trunk = data.qpos[base:base + 3].copy()
        wheel_geoms = gm.wheel_geom_ids(model)
        wheel_y = tuple(float(np.mean(data.geom_xpos[list(gs), 1]) - trunk[1]) for gs in wheel_geoms)
        radius = float(np.mean([_wheel_radius(model, gs[0]) for gs in wheel_geoms]))
        trunk_y_axis = data.xmat[model.jnt_bodyid[jid[0]]].reshape(3, 3)[:, 1]  # hip body ~ trunk at stance
        sign = tuple(float(np.sign(np.dot(data.xaxis[jid[N_LEG + k]], trunk_y_axis)) or 1.0) for k in range(4))
        lower = tuple(float(model.jnt_range[j, 0]) for j in jid[:N_LEG])
        upper = tuple(float(model.jnt_range[j, 1]) for j in jid[:N_LEG])
        mujoco.mj_comPos(model, data)
        root = model.body_rootid[model.jnt_bodyid[jid[0]]]
        cg = data.subtree_com[root]
        floor_z = min(float(data.xanchor[jid[N_LEG + k], 2]) for k in range(4)) - radius
        unsprung = float(np.mean([model.body_mass[model.jnt_bodyid[jid[3 * k + CALF]]]
                                  + model.body_mass[model.jnt_bodyid[jid[N_LEG + k]]] for k in range(4)]))
        return cls(thigh_length=l1, calf_length=l2, wheel_radius=radius, wheel_y=wheel_y, wheel_sign=sign,
                   stance=tuple(float(s) for s in stance), leg_lower=lower, leg_upper=upper,
                   mass=float(np.sum(model.body_mass)), stance_height=float(trunk[2] - floor_z),
                   cg_height=float(cg[2] - floor_z), unsprung_mass=unsprung,
                   g=float(-model.opt.gravity[2]) or 9.81)


def _wheel_radius(model, g: int) -> float:
    import mujoco

    if model.geom_type[g] in (mujoco.mjtGeom.mjGEOM_CYLINDER, mujoco.mjtGeom.mjGEOM_SPHERE,
                              mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_ELLIPSOID):
        return float(model.geom_size[g, 0])
    return float(np.max(model.geom_aabb[g, 3:]))  # a mesh wheel: its largest half extent


# --------------------------------------------------------------------------- pure kinematics


def leg_fk(q_thigh, q_calf, l1: float, l2: float):
    """(x, h): axle fore-aft offset and depth below the thigh joint (h > 0), sagittal plane."""
    x = -(l1 * np.sin(q_thigh) + l2 * np.sin(q_thigh + q_calf))
    h = l1 * np.cos(q_thigh) + l2 * np.cos(q_thigh + q_calf)
    return x, h


def leg_ik(x, h, l1: float, l2: float):
    """(q_thigh, q_calf) putting the axle at (x, h) below the thigh joint, knee bent backwards
    (q_calf < 0, as the Go2's). Unreachable distances are clipped to the reachable annulus."""
    d2 = np.clip(x * x + h * h, (l1 - l2) ** 2 + 1e-9, (l1 + l2) ** 2 - 1e-9)
    c = np.clip((d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0)
    q_calf = -np.arccos(c)
    q_thigh = np.arctan2(-x, h) - np.arctan2(l2 * np.sin(q_calf), l1 + l2 * np.cos(q_calf))
    return q_thigh, q_calf


def leg_depth_range(geom: LegGeometry, margin: float) -> tuple[float, float]:
    """Axle depths the knee range allows (with `margin` [rad] kept from both calf limits)."""
    l1, l2 = geom.thigh_length, geom.calf_length
    calf_lo = max(geom.leg_lower[CALF], geom.leg_lower[3 + CALF]) + margin  # most bent
    calf_hi = min(geom.leg_upper[CALF], geom.leg_upper[3 + CALF]) - margin  # most stretched
    d = lambda qc: math.sqrt(l1 * l1 + l2 * l2 + 2 * l1 * l2 * math.cos(qc))  # noqa: E731
    return d(calf_lo), d(calf_hi)


def lean_depths(theta: float, geom: LegGeometry, margin: float = 0.05, warp: float = 0.0) -> np.ndarray:
    """Axle depths below the thigh joints per leg (SDK order) that roll the trunk by theta.

    h_left - h_right = w tan(theta) (left legs shorter for theta < 0, a left lean); centered on
    the stance depth h0 and shifted down together if the longer leg would overstretch.
    """
    x0, h0 = geom.stance_axle
    half = 0.5 * geom.feet_width * math.tan(theta)
    lo, hi = leg_depth_range(geom, margin)
    reach_hi = math.sqrt(max(hi * hi - x0 * x0, 1e-9))
    reach_lo = math.sqrt(max(lo * lo - x0 * x0, 1e-9))
    h_left, h_right = h0 + half, h0 - half
    over = max(h_left, h_right) - reach_hi
    if over > 0:
        h_left, h_right = h_left - over, h_right - over
    h = np.where(LEFT, h_left, h_right) + warp * WARP
    return np.clip(h, reach_lo, reach_hi)


def lean_leg_angles(theta: float, geom: LegGeometry, margin: float = 0.05, warp: float = 0.0) -> np.ndarray:
    """12 leg joint angles (SDK order) for a trunk roll theta: hips at the stance, thigh and
    calf from the planar IK at the depths of `lean_depths`, clamped to the joint ranges."""
    x0, _ = geom.stance_axle
    h = lean_depths(theta, geom, margin, warp)
    q_thigh, q_calf = leg_ik(np.full(4, x0), h, geom.thigh_length, geom.calf_length)
    q = np.empty(N_LEG)
    q[HIP::3] = geom.stance[HIP]
    q[THIGH::3] = q_thigh
    q[CALF::3] = q_calf
    return np.clip(q, geom.leg_lower, geom.leg_upper)


def gravity_torques(q_legs: np.ndarray, geom: LegGeometry, load_n) -> np.ndarray:
    """Motor torques (12, SDK order) that hold a vertical axle load `load_n` [N] per leg
    statically: tau = -J^T f with f the floor's upward push on the axle (sagittal plane)."""
    l1, l2 = geom.thigh_length, geom.calf_length
    q1, q2 = q_legs[THIGH::3], q_legs[CALF::3]
    x, _ = leg_fk(q1, q2, l1, l2)
    f = np.broadcast_to(np.asarray(load_n, dtype=float), (4,))
    # z_axle = -h; dz/dq1 = -x, dz/dq2 = l2 sin(q1 + q2); the floor pushes +z
    tau = np.zeros(N_LEG)
    tau[THIGH::3] = -(-x) * f
    tau[CALF::3] = -(l2 * np.sin(q1 + q2)) * f
    return tau


def leg_loads(q_legs, tau_legs, tau_wheels, geom: LegGeometry) -> np.ndarray:
    """Vertical axle loads [N] per leg (SDK order) estimated from the joint torques, as a
    spring scale: the thigh and calf motors' torques tau_m balance the floor's push f on the
    axle and the wheel motor's reaction (-tau_w about the axle, felt by both joints):
    J^T f = -tau_m + tau_w (1, 1)  ->  f = (F_x, F_z), trunk frame, sagittal plane; the floor
    also carries the calf and wheel below the joints (their weight is added)."""
    l1, l2 = geom.thigh_length, geom.calf_length
    q1, q2 = np.asarray(q_legs)[THIGH::3], np.asarray(q_legs)[CALF::3]
    x, h = leg_fk(q1, q2, l1, l2)
    z = -h
    t1 = -np.asarray(tau_legs)[THIGH::3] + np.asarray(tau_wheels)
    t2 = -np.asarray(tau_legs)[CALF::3] + np.asarray(tau_wheels)
    # J = [[dx/dq1, dx/dq2], [dz/dq1, dz/dq2]] = [[z, -l2 c12], [-x, l2 s12]]; solve J^T f = t
    a, b = z, -x  # first row of J^T: (dx/dq1, dz/dq1)
    c, d = -l2 * np.cos(q1 + q2), l2 * np.sin(q1 + q2)  # second row: (dx/dq2, dz/dq2)
    det = a * d - b * c
    det = np.where(np.abs(det) < 1e-6, 1e-6, det)
    return (a * t2 - c * t1) / det + geom.unsprung_mass * geom.g  # + what hangs below the knee


def wheel_surface_speeds(v: float, psi_dot: float, geom: LegGeometry, width_factor: float) -> np.ndarray:
    """Tire surface speeds (FR, FL, RR, RL) [m/s] of a skid-steer differential drive:
    v_i = v - psi_dot * k_w * y_i (right wheels faster in a left turn)."""
    return v - psi_dot * width_factor * np.asarray(geom.wheel_y)


# --------------------------------------------------------------------------- the low level


def wheel_torque_limit(tau, qd, tau_max, speed_max: float, knee: float = 0.0) -> np.ndarray:
    """Wheel torques under a motor's torque-speed limit: torque that drives a wheel faster in
    the direction it spins falls linearly from tau_max at |qd| = knee to 0 at |qd| = speed_max
    (knee 0 or >= speed_max: full torque up to the cap, none beyond); braking torque is never
    cut. speed_max <= 0: no limit. All arrays per wheel."""
    tau = np.asarray(tau, dtype=float)
    if speed_max <= 0:
        return tau
    qd, tau_max = np.asarray(qd, dtype=float), np.asarray(tau_max, dtype=float)
    speed = np.abs(qd)
    if 0 < knee < speed_max:
        share = np.clip((speed_max - speed) / (speed_max - knee), 0.0, 1.0)
    else:
        share = (speed < speed_max).astype(float)
    avail = tau_max * share
    return np.where(tau * qd > 0, np.clip(tau, -avail, avail), tau)
