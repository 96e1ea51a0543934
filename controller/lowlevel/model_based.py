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

import numpy as np

from controller.model import PSI_DOT, THETA, V
from controller.params import ModelBasedParams, Params
from controller.lowlevel.command import LowLevelCommand
from controller.robot.legs import (
    CALF, HIP, JointTargets, LegGeometry, N_JOINT, N_LEG, THIGH, gravity_torques, lean_leg_angles, leg_fk, leg_loads, wheel_surface_speeds,
)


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
