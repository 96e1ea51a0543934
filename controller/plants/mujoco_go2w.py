"""MuJoCo Go2-W plant: our own MJCF by default, or any Go2-W MJCF (Unitree's included).

The low level (controller.lowlevel.model_based) sends 16 joint targets at 50 Hz; `step`
runs the firmware PD (eq. PD) with the model's actuator torque limits at every physics step
(500 Hz) and steps MuJoCo. Everything the plant reports is measured off the simulation:
  * `state`: z = [x, y, psi, psi_dot, theta, theta_dot, v, beta] of the trunk frame, as
    motion capture gives it: ZYX Euler angles (psi continuous across laps, theta the roll
    about the forward axis, right-handed: theta < 0 leans left), psi_dot and theta_dot the
    Euler angle rates, v the forward speed in the horizontal heading frame and
    beta = atan2(v_lat, v_long).
  * `telemetry()`: per-wheel normal loads summed over the contacts of each tire with the
    floor; LTR from them, ((N_FR + N_RR) - (N_FL + N_RL)) / sum (> 0 when the right wheels
    carry more, i.e. in a left turn); a_y the lateral acceleration of the robot's center of
    mass in the heading frame, from the horizontal contact forces (the only external
    horizontal forces: a_y = F_lat / m), low-pass filtered; and in `extra` the paper's LTR
    formula (eq. ltr) from that a_y and the measured roll, with the paper's h and w and with
    the model's own CG height and tire track, so measured and predicted LTR sit side by side.
  * events: "lift_off" once per wheel and episode when its load stays ~0 while moving;
    "rollover" (and `rolled_over`) when roll or pitch passes the limit or any robot geom
    other than a tire touches the floor.

Tire contact (params.mujoco, applied to whatever model is loaded): MuJoCo's default hard
contact makes skid-steered wheels hop (loads jumping between 0 and 3x while yawing, also on a
plain rigid 4-wheel box), so the tires get a soft onset (solimp d0 = 0 over 1 cm); and the
sliding friction is 0.6 rather than the models' 0.8, at which the full-Coulomb scrub of skid
steering saturates the hip and thigh motors (23.7 N m; 5-7 % of the samples even with the low
level's traction limit) and the robot rolls over in the first lap, roll ON and OFF. Both are
switchable (soft_tires, wheel_friction = 0 keeps the model's value).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from controller.lowlevel.factory import LowLevel, make_lowlevel
from controller.robot.legs import LegGeometry, JointTargets, lean_leg_angles, pd_torques, wheel_torque_limit
from controller.model import BETA, PSI, PSI_DOT, THETA, THETA_DOT, V, X, Y, ltr, ltr_hw
from controller.params import MujocoParams, Params
from controller.robot import go2w_model as gm
from controller.plants.base import LiftOffWatch, PlantEvent, PlantTelemetry
from controller.plants.pose import euler_to_quat, quat_to_euler, trunk_state, wrap
from controller.policy.sensing import rotate_into_body

N_LEG = 12


def tire_overrides(model: mujoco.MjModel, mp: MujocoParams) -> None:
    """params.mujoco's contact options on every tire geom of `model` (the plant's and the
    training env's robot alike). A tire geom gets priority >= 1 (its own friction, solref and
    solimp win over the floor's) and condim >= 3 (Unitree's model has a second, condim-1 tire
    mesh that would otherwise turn frictionless)."""
    if mp.impratio > 0:
        model.opt.impratio = mp.impratio
    if not (mp.wheel_friction > 0 or mp.soft_tires):
        return
    for gs in gm.wheel_geom_ids(model):
        for g in gs:
            model.geom_priority[g] = max(int(model.geom_priority[g]), 1)
            model.geom_condim[g] = max(int(model.geom_condim[g]), 3)
            if mp.wheel_friction > 0:
                model.geom_friction[g, 0] = mp.wheel_friction
            if mp.soft_tires:
                model.geom_solimp[g] = mp.tire_solimp
                model.geom_solref[g] = mp.tire_solref


class MujocoGo2WPlant:
    name = "mujoco"

    def __init__(self, params: Params = Params(), model_path: str | None = None, seed: int = 0):
        self.params = params
        mp = params.mujoco
        self.model_path = str(model_path) if model_path is not None else None
        self.model = gm.load_model(model_path, params.go2w)
        m = self.model
        m.opt.timestep = mp.timestep_s
        self.wheel_geoms = gm.wheel_geom_ids(m)
        tire_overrides(m, params.mujoco)
        self.data = mujoco.MjData(m)
        self.act = gm.actuator_ids(m)
        self.qadr = gm.joint_qpos_ids(m)
        self.vadr = gm.joint_dof_ids(m)
        self.base_q = gm.free_joint_qpos_id(m)
        free = int(np.flatnonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0])
        self.base_v = int(m.jnt_dofadr[free])
        self.trunk_body = int(m.jnt_bodyid[free])
        self.tau_max = gm.torque_limits(m)
        self.geometry = LegGeometry.from_model(m, params.go2w.stance)
        self.mass = float(np.sum(m.body_mass))
        # geom -> wheel index (-1: not a tire); floor = geoms of the world body
        self._owner = np.full(m.ngeom, -1, dtype=int)
        for k, gs in enumerate(self.wheel_geoms):
            self._owner[list(gs)] = k
        self._world = m.geom_bodyid == 0
        self._floor = [int(g) for g in np.flatnonzero(self._world & ((m.geom_contype != 0) | (m.geom_conaffinity != 0)))]
        if not self._floor:
            raise gm.ModelError("the model has no floor (no colliding geom on the world body): use a scene MJCF")
        self._substeps_cache: dict[float, int] = {}
        self._rng = np.random.default_rng(seed)
        self._events: list[PlantEvent] = []
        self.rolled_over = False
        self.reset(np.zeros(8))

    # ------------------------------------------------------------------ setup

    def make_lowlevel(self, params: Params) -> LowLevel:
        inner = make_lowlevel(params, self.geometry, self.tau_max)
        if params.mujoco.delivery_gains:
            from controller.lowlevel.delivery import DeliveredLowLevel

            return DeliveredLowLevel(inner, params.delivery)
        return inner

    def reset(self, z0) -> None:
        """Stand at (x, y, psi) of z0 on the stance (leaning at z0's theta), tires on the floor,
        moving at z0's v, beta, psi_dot and theta_dot with the wheels spinning to match."""
        z0 = np.asarray(z0, dtype=float)
        m, d, geom = self.model, self.data, self.geometry
        mujoco.mj_resetData(m, d)
        b = self.base_q
        d.qpos[self.qadr[:N_LEG]] = lean_leg_angles(float(z0[THETA]), geom, self.params.model_based.knee_margin)
        d.qpos[self.qadr[N_LEG:]] = 0.0
        d.qpos[b:b + 3] = (z0[X], z0[Y], 1.0)
        d.qpos[b + 3:b + 7] = euler_to_quat(float(z0[THETA]), 0.0, float(z0[PSI]))
        mujoco.mj_kinematics(m, d)
        gap = min(mujoco.mj_geomDistance(m, d, g, f, 2.0, None) for gs in self.wheel_geoms for g in gs
                  for f in self._floor)
        d.qpos[b + 2] -= gap + self.params.mujoco.initial_penetration_m
        # velocities: trunk (world linear, body angular), wheels rolling at the ground speed
        psi, v, beta = float(z0[PSI]), float(z0[V]), float(z0[BETA])
        v_lat = v * math.tan(beta)
        dv = self.base_v
        d.qvel[dv:dv + 3] = (v * math.cos(psi) - v_lat * math.sin(psi), v * math.sin(psi) + v_lat * math.cos(psi), 0.0)
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, d.qpos[b + 3:b + 7])
        rot = rot.reshape(3, 3)
        w_body = rot.T @ np.array([0.0, 0.0, float(z0[PSI_DOT])])
        w_body[0] += float(z0[THETA_DOT])
        d.qvel[dv + 3:dv + 6] = w_body
        surface = v - float(z0[PSI_DOT]) * np.asarray(geom.wheel_y)
        d.qvel[self.vadr[N_LEG:]] = np.asarray(geom.wheel_sign) * surface / geom.wheel_radius
        mujoco.mj_forward(m, d)
        self._t = 0.0
        self._psi = float(z0[PSI])
        self._events = []
        self.rolled_over = False
        self._lift = LiftOffWatch.from_params(self.params.mujoco)
        self._a_lat = 0.0  # filtered lateral CG acceleration (heading frame)
        self._steps = 0
        self._tau = np.zeros(len(self.act))
        self._loads = np.zeros(4)
        self._f_world = np.zeros(3)
        self._bad_contact = False
        self._contacts()

    # ------------------------------------------------------------------ stepping

    def _n_substeps(self, dt: float) -> int:
        n = self._substeps_cache.get(dt)
        if n is None:
            n = max(1, int(round(dt / self.model.opt.timestep)))
            self._substeps_cache[dt] = n
        return n

    def step(self, target: JointTargets, dt: float) -> None:
        if not isinstance(target, JointTargets):
            raise TypeError(f"the mujoco plant takes JointTargets from its low level, got {type(target).__name__}")
        m, d = self.model, self.data
        q_des = np.concatenate([target.q_des, np.zeros(4)])
        pos_mask = np.r_[np.ones(N_LEG), np.zeros(4)]
        kp = target.kp * pos_mask  # wheels: no position term whatever kp says
        mp = self.params.mujoco
        every = mp.contact_every
        h = m.opt.timestep
        for _ in range(self._n_substeps(dt)):
            q = d.qpos[self.qadr]
            q_des[N_LEG:] = q[N_LEG:]
            qd = d.qvel[self.vadr]
            tau = pd_torques(q, qd, q_des, target.qd_des, kp, target.kd, self.tau_max)
            if mp.wheel_speed_max > 0:
                tau[N_LEG:] = wheel_torque_limit(tau[N_LEG:], qd[N_LEG:], self.tau_max[N_LEG:], mp.wheel_speed_max,
                                                 mp.wheel_torque_knee)
            d.ctrl[self.act] = tau
            mujoco.mj_step(m, d)
            self._t += h
            self._steps += 1
            if self._steps % every == 0:
                self._contacts(h * every)
                self._check_events()
        self._tau = tau
        self._unwrap_psi(self._yaw())

    def _unwrap_psi(self, yaw: float) -> float:
        """Continuous heading: yaw in (-pi, pi] unwrapped against the last value (every step call)."""
        self._psi += wrap(yaw - self._psi)
        return self._psi

    # ------------------------------------------------------------------ contacts

    def _contacts(self, dt_filter: float | None = None) -> None:
        """Per-wheel normal loads, total contact force on the robot (world), non-tire contacts."""
        m, d = self.model, self.data
        loads = np.zeros(4)
        f_world = np.zeros(3)
        bad = False
        n = d.ncon
        if n:
            con = d.contact
            g = np.asarray(con.geom[:n])
            active = np.asarray(con.efc_address[:n]) >= 0  # excluded contacts carry no force
            world1 = self._world[g[:, 0]]
            world2 = self._world[g[:, 1]]
            robot_geom = np.where(world1, g[:, 1], g[:, 0])
            with_world = world1 ^ world2
            owner = self._owner[robot_geom]
            wrench = np.zeros(6)
            for i in np.flatnonzero(active & with_world):
                mujoco.mj_contactForce(m, d, int(i), wrench)
                if wrench[0] <= 0.0:
                    continue
                k = owner[i]
                if k < 0:
                    bad = True
                    continue
                loads[k] += wrench[0]
                f = np.asarray(con.frame[i]).reshape(3, 3).T @ wrench[:3]  # on geom2
                f_world += f if world1[i] else -f
        self._loads, self._f_world, self._bad_contact = loads, f_world, bad
        if dt_filter is not None:
            psi = self._yaw()
            a_lat = (-math.sin(psi) * f_world[0] + math.cos(psi) * f_world[1]) / self.mass
            alpha = min(1.0, dt_filter / max(self.params.mujoco.accel_filter_s, 1e-9))
            self._a_lat += alpha * (a_lat - self._a_lat)

    def _yaw(self) -> float:
        _, _, yaw = quat_to_euler(self.data.qpos[self.base_q + 3:self.base_q + 7])
        return yaw

    def _check_events(self) -> None:
        mp = self.params.mujoco
        roll, pitch, _ = quat_to_euler(self.data.qpos[self.base_q + 3:self.base_q + 7])
        if not self.rolled_over:
            why = None
            if abs(roll) > mp.rollover_angle_rad or abs(pitch) > mp.rollover_angle_rad:
                why = f"roll {roll:+.2f} rad, pitch {pitch:+.2f} rad"
            elif self._bad_contact:
                why = "a body other than a tire touched the floor"
            if why:
                self.rolled_over = True
                self._events.append(PlantEvent(self._t, "rollover", why))
        vel = self.data.qvel[self.base_v:self.base_v + 2]
        self._events += self._lift.update(self._t, self._loads, math.hypot(vel[0], vel[1]))

    # ------------------------------------------------------------------ outputs

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        d = self.data
        b, dv = self.base_q, self.base_v
        z = trunk_state(d.qpos[b:b + 3], d.qpos[b + 3:b + 7], d.qvel[dv:dv + 3], d.qvel[dv + 3:dv + 6], self._psi)
        self._psi = float(z[PSI])
        return z

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q, qd) of the 16 joints in SDK order (wheel q: the continuous angle)."""
        return self.data.qpos[self.qadr].copy(), self.data.qvel[self.vadr].copy()

    def body_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(lin_vel_b, ang_vel_b) of the trunk in its own frame: the free joint's qvel holds the
        linear velocity in the world frame (rotated here) and the angular one in the body frame."""
        b, dv = self.base_q, self.base_v
        return rotate_into_body(self.data.qpos[b + 3:b + 7], self.data.qvel[dv:dv + 3]), self.data.qvel[dv + 3:dv + 6].copy()

    def wheel_loads(self) -> np.ndarray:
        """Normal force on each tire (FR, FL, RR, RL) [N] now."""
        self._contacts()
        return self._loads.copy()

    def telemetry(self) -> PlantTelemetry:
        self._contacts()
        loads = self._loads
        total = float(np.sum(loads))
        ltr_meas = float(((loads[0] + loads[2]) - (loads[1] + loads[3])) / total) if total > 1e-6 else 0.0
        z = self.state
        a_y = float(self._a_lat)
        vp = self.params.vehicle
        geom = self.geometry
        roll, pitch, _ = quat_to_euler(self.data.qpos[self.base_q + 3:self.base_q + 7])
        extra = {
            "ltr_formula": float(ltr(a_y, z[THETA], vp)),
            # The same formula with our model's own CG height and feet width (floats: math, as before).
            "ltr_formula_model": float(ltr_hw(a_y, float(z[THETA]), geom.cg_height, geom.feet_width, vp.g)),
            "load_sum": total,
            "base_height": float(self.data.qpos[self.base_q + 2]),
            "pitch": pitch,
            "wheel_tau": [float(t) for t in self._tau[N_LEG:]],
            "leg_tau_max": float(np.max(np.abs(self._tau[:N_LEG]))),
        }
        return PlantTelemetry(a_y=a_y, ltr=ltr_meas, wheel_loads=tuple(float(x) for x in loads), extra=extra)

    def pop_events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out
