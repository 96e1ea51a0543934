"""Four-wheel plant: per-wheel normal loads, saturating tires, skid steer, suspension roll.

The bicycle plant cannot show what roll control buys, because nothing in it depends on load
transfer. Here the wheels' friction limits do (DESIGN.md, physics notes).

Planar rigid body, four wheels at the Go2-W's geometry from `params.vehicle` (track w,
wheelbase L = L_f + L_r, CG height h, m, I_z), body frame x forward, y left, r = psi_dot:
    m (v_x_dot - r v_y) = sum F_x,i      m (v_y_dot + r v_x) = sum F_y,i
    I_z r_dot = sum (x_i F_y,i - y_i F_x,i)          (no steering: skid steer)
Normal loads (tires.quasi_static_loads): static axle split m g (L_r, L_f)/L, longitudinal
    transfer m a_x h / L, per axle (N_R - N_L)/(N_R + N_L) = LTR = 2h/w (a_y/g cos(theta) +
    sin(theta)) (eq. ltr) with the real body roll theta. a_x, a_y are the CG accelerations
    sum F / m of the previous step (a 2 ms lag instead of solving the algebraic loop).
Tires (tires.py): slip angle tan(alpha_i) = v_y,i / max(|v_x,i|, v_guard); brush (Fiala)
    lateral force, cornering stiffness proportional to load (C_i = C_axle N_i / N_axle,0, so
    the axle totals are the paper's C_af, C_ar at static load and the plant reduces to the
    paper's bicycle at small slip), saturating at mu_i N_i; load-sensitive mu_i (a real tire
    property: uneven loads cost total grip).
Wheel controller (the plant's own low level, a traction controller): drive force m a_x and
    yaw moment M_psi, each times its delivery gain, become side totals F_R,L = F/2 +- M_psi/w.
    Each wheel may carry sqrt((mu_i N_i)^2 - F_y,i^2) longitudinally (friction circle, the
    lateral force served first); the drive force is limited to the weaker side, the yaw pair
    to what both sides have left, and each side's total is split front/rear by normal-load
    share. So |F_i| <= mu_i N_i always, and unloaded inner wheels cap the yaw moment the
    robot can make: the mechanism roll control acts on.
Roll (leg suspension tracking the low level's lean target, physical signs):
    I_x theta_ddot = K (theta_ref - theta) - D theta_dot + m h (a_y cos(theta) + g sin(theta))
    with K = I_x wn^2 + m g h, D = 2 zeta wn I_x, theta_ref clipped to the legs' stroke.
    The paper's eq. (roll) writes the last two terms with the opposite sign (a hanging
    pendulum); on the robot the CG is above the roll axis, gravity tips it further and the
    centrifugal force rolls it OUTWARD (theta > 0 in a left turn, raising LTR). Roll OFF
    (lean target 0) therefore rolls the body slightly outward; roll ON leans it towards the
    MPC's predicted theta. M_theta is not applied: the legs' suspension realises the lean.
Lift-off and rollover: a wheel whose load would be <= 0 carries none (LTR clipped at +-1) and
    a "lift_off" event is reported once per episode. While the inner wheels are off the
    ground the robot pivots about the outer contact line by a tipping angle phi,
    I_o phi_ddot = m (a_out z_G + g u_G) (overturning moment, = m g w/2 (|LTR| - 1) at
    phi = 0; I_o = I_x + m w^2/4), landing again if the moment reverses; "rollover" when the
    CG passes over the outer contact line (u_G >= 0). (params.plant.rollover_s, the
    bicycle's time-based criterion, is not used.)

Integration at the loop's dt (about 9 us a step): the stiff lateral pair (v_y, r) (tire
damping C/v, ~1000/s at the low-speed guard, beyond explicit Euler at 2 ms) by linearly
implicit Euler in the body frame, v_x, heading, position and roll by semi-implicit Euler.
Plain floats and `math` throughout: a NumPy call costs more than a whole step.

State as motion capture gives it: z = [x, y, psi, psi_dot, theta, theta_dot, v, beta], with
v = v_x (forward speed of the body), beta = atan2(v_y, v_x), theta the total body roll
(suspension roll plus any tipping), theta < 0 leaning left.
"""

from __future__ import annotations

import math

import numpy as np

from controller.lowlevel.direct import DirectLowLevel
from controller.params import Params
from controller.plants.base import LowLevelCommand, PlantEvent, PlantTelemetry
from controller.plants.tires import (fiala_lateral, load_sensitive_mu, longitudinal_capacity, quasi_static_loads,
                                     side_forces, split_side)

WHEELS = ("FR", "FL", "RR", "RL")


class FourWheelPlant:
    name = "fourwheel"

    def __init__(self, params: Params = Params(), seed: int = 0):
        self.params = params
        self.seed = seed  # deterministic plant: nothing is random (command noise is the bicycle's)
        p, fw = params.vehicle, params.fourwheel
        self._m, self._g, self._h, self._w = p.m, p.g, p.h, p.w
        self._l_f, self._l_r, self._i_z, self._i_x = p.l_f, p.l_r, p.i_z, p.i_x
        self._v_guard = p.v_guard
        length = p.l_f + p.l_r
        n_f0 = p.m * p.g * p.l_r / length  # static front axle load
        n_r0 = p.m * p.g * p.l_f / length
        # Per wheel: (x_i, y_i, cornering stiffness per newton of load).
        c_f, c_r = p.c_af / n_f0, p.c_ar / n_r0
        self._wheels = ((p.l_f, -0.5 * p.w, c_f), (p.l_f, 0.5 * p.w, c_f),
                        (-p.l_r, -0.5 * p.w, c_r), (-p.l_r, 0.5 * p.w, c_r))
        self._mu, self._k_mu, self._n0 = fw.mu, fw.load_sensitivity, p.m * p.g / 4.0
        self._k_roll = p.i_x * fw.roll_wn**2 + p.m * p.g * p.h
        self._d_roll = 2.0 * fw.roll_zeta * fw.roll_wn * p.i_x
        self._lean_max = fw.lean_max
        self._i_tip = p.i_x + p.m * p.w**2 / 4.0  # about the outer contact line
        self._gain_ax, self._gain_mpsi = params.delivery.a_x, params.delivery.m_psi
        self._events: list[PlantEvent] = []
        self.reset(np.zeros(8))

    def make_lowlevel(self, params: Params) -> DirectLowLevel:
        del params
        return DirectLowLevel()

    # -- state -------------------------------------------------------------------------

    def reset(self, z0) -> None:
        z = [float(a) for a in z0]
        self._x, self._y, self._psi, self._r, self._th, self._thd, v, beta = z
        self._vx, self._vy = v, v * math.tan(beta)
        self._phi = self._phid = 0.0
        self._side = 1.0
        self._t = 0.0
        self._events.clear()
        self._lifted = [False] * 4
        self.rolled_over = False
        self._loads = (0.0,) * 4
        self._fx = self._fy = self._fmax = (0.0,) * 4
        self._m_z_wheels = 0.0
        # CG accelerations feeding the first step's loads: iterate the loads <-> lateral-force
        # loop at the start state (slip forces only, no command yet).
        self._ax = self._ay = 0.0
        for _ in range(3):
            self._forces(v, v * math.tan(beta), 0.0, 0.0)

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        s = self._side
        return np.array([self._x, self._y, self._psi, self._r, self._th + s * self._phi,
                         self._thd + s * self._phid, self._vx, math.atan2(self._vy, self._vx)])

    # -- physics -----------------------------------------------------------------------

    def _forces(self, vx: float, vy: float, f_drive: float, m_psi: float):
        """Loads and wheel forces at the current state; updates self._ax, self._ay.

        Returns (sum F_x, sum F_y, M_z, S0, S1, S2), S_k = -sum_i dF_y,i/dv_y,i x_i^k (the tire
        damping the implicit lateral update needs).
        """
        n_fr, n_fl, n_rr, n_rl, ltr = quasi_static_loads(
            self._ax, self._ay, self._th, self._m, self._g, self._h, self._w, self._l_f, self._l_r)
        if self._phi > 0.0 or abs(ltr) >= 1.0:  # inner wheels off the ground
            n_f, n_r = max(n_fr + n_fl, 0.0), max(n_rr + n_rl, 0.0)
            if (ltr > 0.0) if self._phi == 0.0 else (self._side > 0.0):
                loads = (n_f, 0.0, n_r, 0.0)
            else:
                loads = (0.0, n_f, 0.0, n_r)
        else:
            loads = (max(n_fr, 0.0), max(n_fl, 0.0), max(n_rr, 0.0), max(n_rl, 0.0))
        self._ltr_raw = ltr
        self._loads = loads

        # Lateral tire forces from the slip angles; what each friction circle leaves for F_x.
        r = self._r
        mu, k_mu, n0, v_guard = self._mu, self._k_mu, self._n0, self._v_guard
        fys, fmaxs, caps, dens, slopes = [], [], [], [], []
        for (xi, yi, c_per_n), n in zip(self._wheels, loads):
            den = max(abs(vx - r * yi), v_guard)
            f_max = load_sensitive_mu(mu, k_mu, n, n0) * n
            fy, slope = fiala_lateral((vy + r * xi) / den, c_per_n * n, f_max)
            fys.append(fy)
            fmaxs.append(f_max)
            caps.append(longitudinal_capacity(f_max, fy))
            dens.append(den)
            slopes.append(slope)
        # Wheel controller: side totals from the command within capacity, then per wheel.
        f_right, f_left = side_forces(f_drive, m_psi, self._w, caps[0] + caps[2], caps[1] + caps[3])
        fx_fr, fx_rr = split_side(f_right, loads[0], loads[2], caps[0], caps[2])
        fx_fl, fx_rl = split_side(f_left, loads[1], loads[3], caps[1], caps[3])
        fxs = (fx_fr, fx_fl, fx_rr, fx_rl)

        fx_sum = fy_sum = m_z = s0 = s1 = s2 = 0.0
        for (xi, yi, _), fx, fy, den, slope in zip(self._wheels, fxs, fys, dens, slopes):
            fx_sum += fx
            fy_sum += fy
            m_z += xi * fy - yi * fx
            ki = slope / den  # -dF_y,i / dv_y,i
            s0 += ki
            s1 += ki * xi
            s2 += ki * xi * xi
        self._fx, self._fy, self._fmax = fxs, fys, fmaxs
        self._ax, self._ay = fx_sum / self._m, fy_sum / self._m
        return fx_sum, fy_sum, m_z, s0, s1, s2

    def step(self, command: LowLevelCommand, dt: float) -> None:
        m, i_z = self._m, self._i_z
        vx, vy, r = self._vx, self._vy, self._r
        f_drive = m * self._gain_ax * command.a_x
        if vx <= 0.0 and f_drive < 0.0:  # brakes stop the wheels, they do not drive backwards
            f_drive = 0.0
        m_psi = self._gain_mpsi * command.m_psi
        fx, fy, m_z, s0, s1, s2 = self._forces(vx, vy, f_drive, m_psi)
        self._m_z_wheels = 0.5 * self._w * ((self._fx[0] + self._fx[2]) - (self._fx[1] + self._fx[3]))

        # (v_y, r) linearly implicit Euler in the body frame: (I - dt J) d = dt f with
        # f = (F_y/m - r v_x, M_z/I_z), J = -[[S0/m, S1/m + v_x], [S1/I_z, S2/I_z]]. f = 0 in a
        # steady turn, so the implicit correction leaves steady states exact.
        f1, f2 = fy / m - r * vx, m_z / i_z
        a11, a12 = 1.0 + dt * s0 / m, dt * (s1 / m + vx)
        a21, a22 = dt * s1 / i_z, 1.0 + dt * s2 / i_z
        det = a11 * a22 - a12 * a21
        self._vy = vy = vy + dt * (a22 * f1 - a12 * f2) / det
        self._r = r = r + dt * (a11 * f2 - a21 * f1) / det
        # v_x with the new (v_y, r): symplectic in the frame rotation, so a fast spin cannot
        # pump speed into the body numerically.
        self._vx = vx = vx + dt * (fx / m + r * vy)
        self._psi += dt * r
        c, s = math.cos(self._psi), math.sin(self._psi)
        self._x += dt * (vx * c - vy * s)
        self._y += dt * (vx * s + vy * c)

        # Leg suspension roll (semi-implicit Euler), physical signs (module docstring).
        th, a_y = self._th, self._ay
        lean = min(max(command.lean_target, -self._lean_max), self._lean_max)  # leg stroke
        th_dd = (self._k_roll * (lean - th) - self._d_roll * self._thd
                 + m * self._h * (a_y * math.cos(th) + self._g * math.sin(th))) / self._i_x
        self._thd += dt * th_dd
        self._th = th + dt * self._thd

        self._t += dt
        self._lift_and_tip(dt)

    def _lift_and_tip(self, dt: float) -> None:
        loads = self._loads
        for i in range(4):
            lifted = loads[i] <= 0.0
            if lifted and not self._lifted[i]:
                self._events.append(PlantEvent(self._t, "lift_off", f"{WHEELS[i]} (LTR {self._ltr_raw:+.2f})"))
            self._lifted[i] = lifted
        if self._phi == 0.0:
            if abs(self._ltr_raw) < 1.0:
                return
            self._side = 1.0 if self._ltr_raw > 0.0 else -1.0
        # Pivot about the outer contact line; "out" = towards the loaded side.
        s, h = self._side, self._h
        th_out = s * self._th
        u0, z0 = -0.5 * self._w + h * math.sin(th_out), h * math.cos(th_out)
        cp, sp = math.cos(self._phi), math.sin(self._phi)
        u_g, z_g = u0 * cp + z0 * sp, -u0 * sp + z0 * cp  # CG from the contact line (out, up)
        moment = self._m * (s * self._ay * z_g + self._g * u_g)
        self._phid += dt * moment / self._i_tip
        self._phi += dt * self._phid
        if self._phi <= 0.0:  # back on four wheels
            self._phi = self._phid = 0.0
        elif u_g >= 0.0 and not self.rolled_over:
            self.rolled_over = True
            self._events.append(PlantEvent(self._t, "rollover", f"tipped {math.degrees(self._phi):.0f} deg "
                                           f"towards the {'right' if s > 0 else 'left'}"))

    # -- outputs -----------------------------------------------------------------------

    def telemetry(self) -> PlantTelemetry:
        loads = self._loads
        total = sum(loads)
        ltr = ((loads[0] + loads[2]) - (loads[1] + loads[3])) / total if total > 0.0 else 0.0
        sat = tuple(math.hypot(fx, fy) >= 0.999 * fm if fm > 0.0 else True
                    for fx, fy, fm in zip(self._fx, self._fy, self._fmax))
        return PlantTelemetry(
            a_y=self._ay, ltr=ltr, wheel_loads=tuple(loads),
            extra={
                "a_x": self._ax,
                "fx": tuple(self._fx), "fy": tuple(self._fy), "f_max": tuple(self._fmax),
                "saturated": sat,
                "m_z_wheels": self._m_z_wheels,  # yaw moment the longitudinal forces deliver
                "tip_angle": self._phi,
            },
        )

    def pop_events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out
