"""Model-based low level (50 Hz): the MPC's command to 16 joint targets, and the firmware PD.

The paper's low level is an RL policy; this is the analytic stand-in with the same interface
(sec. RL low level: 12 leg position targets, 4 wheel velocity targets, a per-joint PD
tau = Kp (q_d - q) + Kd (qd_d - qd) run by the firmware at 500 Hz).

Wheels (skid steer). The MPC predicts v_{k+1|k} and psi_dot_{k+1|k}; the wheels get the
surface speeds of a differential drive, v_i = v_cmd - psi_dot_cmd * k_w * y_i (y_i: the
tire's lateral position, left positive), omega_i = v_i / r. A skid-steered robot scrubs its
tires sideways to yaw. With Coulomb friction and equal loads a steady yaw needs the tires'
longitudinal and lateral slips in the ratio of the footprint's half width to half length,
i.e. k_w = 1 + x/y ~ 2 for the Go2-W's near-square footprint (measured on MuJoCo: k_w = 2
gives the commanded yaw rate within 5 % from 1 to 3 m/s). PI loops on the measured yaw rate
and speed (which also absorbs the wheels' joint friction) trim psi_dot_cmd and v_cmd around
the predictions. A friction circle limits how fast v_cmd may change while cornering:
|dv/dt| <= sqrt(A^2 - a_y^2), a_y = v psi_dot measured.

Legs (lean). The body rolls by asymmetric leg extension (hip abduction stays at the stance):
with the tires at lateral +-w/2 on level ground, a roll theta (right hand about the forward
axis, theta < 0 = lean left) needs axle depths below the thigh joints of
h_left = h0 + (w/2) tan(theta), h_right = h0 - (w/2) tan(theta), solved by the planar
2-link IK of each leg (thigh and calf lengths from the model) with the stance's fore-aft axle
offset kept. If the longer leg would pass the knee's stretch limit both are lowered together,
so the lean survives and only the ride height drops. The lean target is theta* of the MPC's
predicted state or its predicted theta (roll ON, params.plant.lean_source) or 0 (roll OFF); a PI loop on the measured roll removes
the sag of the compliant (PD) legs under load transfer. The legs' static sag under the robot's
weight is precompensated in the position targets (q_d = q_ik + tau_g / Kp, what a feedforward
torque would do on a firmware that takes one) and an integral on the thigh and calf errors
keeps a heavily loaded leg from folding. Last, the one load distribution statics leaves free,
the diagonal split (warp), is balanced so the lightest wheel of each diagonal carries the
same load (loads estimated from the leg PD torques, as a spring scale).

Limits and smoothing. A tire's longitudinal force loads the thigh motor through the whole leg
(F_x (h + r)), so each wheel's torque is capped where that would saturate the thigh (traction
limit, at the leg's measured depth): without it the outer rear leg of a hard-accelerating
skid-steer turn folded and the robot rolled over. The lean, speed and yaw-rate targets pass a
first-order low-pass (target_filter_s), which takes the edge off the plan's 10 Hz replan steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.model import PSI_DOT, THETA, V
from controller.params import ModelBasedParams, Params
from controller.plants.base import LowLevelCommand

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

        from controller.plants import go2w_model as gm

        stance = tuple(stance) if stance is not None else tuple(Params().go2w.stance)
        data = mujoco.MjData(model)
        gm.reset_to_stance(model, data, stance, clearance_m=0.0)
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


class ModelBasedLowLevel:
    """50 Hz: LowLevelCommand (+ plant.state, plant.joint_state()) -> JointTargets."""

    def __init__(self, params: Params, geometry: LegGeometry, tau_max=None):
        self.params = params
        self.tau_max = np.full(N_JOINT, np.inf) if tau_max is None else np.asarray(tau_max, dtype=float)
        self.p: ModelBasedParams = params.model_based
        self.geom = geometry
        self.dt = 1.0 / params.rates.policy_hz
        p = self.p
        kp = np.empty(N_JOINT)
        kd = np.empty(N_JOINT)
        kp[0:N_LEG:3], kd[0:N_LEG:3] = p.kp_hip, p.kd_hip
        kp[1:N_LEG:3], kd[1:N_LEG:3] = p.kp_leg, p.kd_leg
        kp[2:N_LEG:3], kd[2:N_LEG:3] = p.kp_leg, p.kd_leg
        kp[N_LEG:], kd[N_LEG:] = 0.0, p.kd_wheel
        self.kp, self.kd = kp, kd
        self.reset()

    def reset(self) -> None:
        self.i_v = 0.0
        self.i_yaw = 0.0
        self.i_roll = 0.0
        self.i_leg = np.zeros(N_LEG)  # integral trim of the leg position targets [rad]
        self.warp = 0.0  # diagonal leg-depth offset [m]: + extends FL and RR, shortens FR and RL
        self._prev: JointTargets | None = None
        self._v_cmd: float | None = None  # last speed command (rate limit)
        self._targets: np.ndarray | None = None  # filtered (lean, v, psi_dot) targets
        self.last: dict = {}

    # -- pieces, each usable alone ------------------------------------------------------

    def wheel_targets(self, v_ref: float, psi_dot_ref: float, v_meas: float, psi_dot_meas: float) -> np.ndarray:
        """Wheel joint speed targets [rad/s] (FR, FL, RR, RL) with the speed and yaw PI trims.

        Friction circle: the speed command may change at most sqrt(A^2 - a_y^2) per second,
        with A = grip_accel_max and a_y = v psi_dot measured, so braking or accelerating never
        asks the tires for more than the cornering leaves (the MPC sees the result and replans).
        """
        p, dt = self.p, self.dt
        e_v = v_ref - v_meas
        e_r = psi_dot_ref - psi_dot_meas
        v_cmd = min(v_ref + p.v_kp * e_v + self.i_v, self.params.mpc.bounds.v_max)  # trims never pass v_max
        # over-rotation (yawing faster than commanded, the onset of a spin): a stiffer P term
        # reverses the differential at once, as a stability control would
        over = psi_dot_meas * e_r < 0 and abs(psi_dot_meas) > abs(psi_dot_ref)
        r_cmd = psi_dot_ref + (p.yaw_kp_over if over else p.yaw_kp) * e_r + self.i_yaw
        limited = False
        if self._v_cmd is not None:
            a_max = p.wheel_accel_max
            if p.grip_accel_max > 0:
                a_lat = abs(v_meas * psi_dot_meas)
                a_max = min(a_max, math.sqrt(max(p.grip_accel_max ** 2 - a_lat ** 2, 0.0)))
                a_max = max(a_max, p.grip_accel_min)
            dv = float(np.clip(v_cmd - self._v_cmd, -a_max * dt, a_max * dt))
            limited = abs(dv) < abs(v_cmd - self._v_cmd) - 1e-12
            v_cmd = self._v_cmd + dv
        if not limited:  # anti-windup: no integration while the limiter holds the speed back
            self.i_v = float(np.clip(self.i_v + p.v_ki * e_v * dt, -p.v_i_max, p.v_i_max))
        self.i_yaw = float(np.clip(self.i_yaw + p.yaw_ki * e_r * dt, -p.yaw_i_max, p.yaw_i_max))
        self._v_cmd = v_cmd
        surface = wheel_surface_speeds(v_cmd, r_cmd, self.geom, p.skid_width_factor)
        self.last.update(v_cmd=v_cmd, psi_dot_cmd=r_cmd, speed_limited=limited)
        return np.asarray(self.geom.wheel_sign) * surface / self.geom.wheel_radius

    def leg_targets(self, lean_target: float, theta_meas: float, q_meas: np.ndarray | None = None) -> np.ndarray:
        """12 leg position targets: lean IK at the roll command (PI on measured roll) and the warp
        offset, plus the gravity precompensation and the integral on the joint errors."""
        p, dt = self.p, self.dt
        e = lean_target - theta_meas
        self.i_roll = float(np.clip(self.i_roll + p.roll_ki * e * dt, -p.roll_i_max, p.roll_i_max))
        theta_cmd = float(np.clip(lean_target + p.roll_kp * e + self.i_roll, -p.lean_max, p.lean_max))
        q = lean_leg_angles(theta_cmd, self.geom, p.knee_margin, warp=self.warp)
        q_ik = q
        if p.gravity_comp > 0:
            load = p.gravity_comp * self.geom.mass * self.geom.g / 4.0
            q = q + gravity_torques(q, self.geom, load) / self.kp[:N_LEG]
        if p.leg_ki > 0 and q_meas is not None:
            # integral on the joint errors: the legs hold the IK pose under any steady load, so a
            # loaded leg does not fold (a folding thigh adds N * x to its own torque)
            self.i_leg = np.clip(self.i_leg + p.leg_ki * (q_ik - q_meas) * dt, -p.leg_i_max, p.leg_i_max)
            self.i_leg[HIP::3] = 0.0
            q = q + self.i_leg
        q = np.clip(q, self.geom.leg_lower, self.geom.leg_upper)
        self.last.update(theta_cmd=theta_cmd)
        return q

    def balance_warp(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray | None:
        """Max-min load balancing on the one load distribution the legs choose freely.

        Statics fix the front/rear and left/right load sums; the diagonal split (warp) is
        set by the legs' compliance. Loads estimated from the PD torques of the last targets;
        an integral loop moves the diagonal leg-depth offset until the lightest wheel of each
        diagonal carries the same load: e = min(N_FL, N_RR) - min(N_FR, N_RL) -> 0.
        """
        p, prev = self.p, self._prev
        if prev is None or p.warp_ki <= 0:
            return None
        q_des = np.concatenate([prev.q_des, q[N_LEG:]])
        tau = np.clip(prev.kp * (q_des - q) + prev.kd * (prev.qd_des - qd), -self.tau_max, self.tau_max)
        loads = leg_loads(q[:N_LEG], tau[:N_LEG], tau[N_LEG:] * np.asarray(self.geom.wheel_sign), self.geom)
        e = min(loads[1], loads[2]) - min(loads[0], loads[3])
        self.warp = float(np.clip(self.warp - p.warp_ki * e * self.dt, -p.warp_max, p.warp_max))
        self.last.update(loads_est=loads, warp=self.warp)
        return loads

    def smooth_targets(self, cmd: LowLevelCommand) -> tuple[float, float, float]:
        """(lean, v, psi_dot) targets after the first-order low-pass of target_filter_s."""
        raw = np.array([cmd.lean_target, cmd.v_target, cmd.psi_dot_target], dtype=float)
        tau = self.p.target_filter_s
        if tau <= 0 or self._targets is None:
            self._targets = raw
        else:
            self._targets = self._targets + min(1.0, self.dt / tau) * (raw - self._targets)
        lean, v, r = (float(x) for x in self._targets)
        return lean, v, r

    def traction_caps(self, q_legs: np.ndarray) -> np.ndarray:
        """Wheel torque bounds [N m] (FR, FL, RR, RL): traction_share * tau_thigh_max * r / (h + r),
        h the axle depth below the thigh joint now (see ModelBasedParams.traction_share)."""
        g = self.geom
        _, h = leg_fk(q_legs[THIGH::3], q_legs[CALF::3], g.thigh_length, g.calf_length)
        lever = np.maximum(np.asarray(h) + g.wheel_radius, g.wheel_radius)
        return self.p.traction_share * self.tau_max[THIGH:N_LEG:3] * g.wheel_radius / lever

    def update(self, cmd: LowLevelCommand, plant) -> JointTargets:
        z = plant.state
        q, qd = plant.joint_state()
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        self.balance_warp(q, qd)
        lean, v_ref, r_ref = self.smooth_targets(cmd)
        qd_des = np.zeros(N_JOINT)
        qd_des[N_LEG:] = self.wheel_targets(v_ref, r_ref, float(z[V]), float(z[PSI_DOT]))
        if self.p.traction_share > 0:
            # a torque limit on the speed loop: the wheel torque Kd (qd_d - qd) stays within the cap
            cap = self.traction_caps(q[:N_LEG])
            band = cap / max(self.p.kd_wheel, 1e-9)
            w = qd[N_LEG:]
            qd_des[N_LEG:] = np.clip(qd_des[N_LEG:], w - band, w + band)
            self.last.update(traction_cap=cap)
        q_des = self.leg_targets(lean, float(z[THETA]), q[:N_LEG])
        out = JointTargets(q_des=q_des, qd_des=qd_des, kp=self.kp, kd=self.kd)
        self._prev = out
        return out
