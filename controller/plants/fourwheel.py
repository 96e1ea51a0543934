"""Four-wheel plant: per-wheel normal loads, combined-slip tires, velocity-controlled skid steer.

The bicycle plant cannot show what roll control buys, because nothing in it depends on load
transfer. Here the wheels' friction limits do (docs/physics.md).

Planar rigid body, four wheels at the Go2-W's geometry from `params.vehicle` (track w,
wheelbase L = L_f + L_r, CG height h, m, I_z), body frame x forward, y left, r = psi_dot:
    m (v_x_dot - r v_y) = sum F_x,i      m (v_y_dot + r v_x) = sum F_y,i
    I_z r_dot = sum (x_i F_y,i - y_i F_x,i)          (no steering: skid steer)
Normal loads (tires.quasi_static_loads): static axle split m g (L_r, L_f)/L, longitudinal
    transfer m a_x h / L, per axle (N_R - N_L)/(N_R + N_L) = LTR = 2h/w (a_y/g cos(theta) +
    sin(theta)) (eq. ltr) with the real body roll theta. a_x, a_y are the CG accelerations of
    the previous step (a 2 ms lag instead of solving the algebraic loop). An axle whose load
    would be <= 0 (pitch) carries none and the other carries m g.
Tires (tires.combined_slip): each contact point moves at (v_x,i, v_y,i) = (v_x - r y_i,
    v_y + r x_i) while its wheel's surface turns at u_i. Longitudinal slip kappa = (u_i -
    v_x,i)/d, lateral slip tan(alpha) = v_y,i/d, d = max(|v_x,i|, v_guard); isotropic brush
    (Fiala) model on sigma = hypot(kappa, tan alpha) with the same stiffness C_i both ways,
    |F| saturating at mu_i N_i, the force opposing the slip vector (Coulomb friction along
    the sliding direction once the patch slides). C_i = C_axle N_i / N_axle,0, so the axle
    totals are the paper's C_af, C_ar at static load and the plant reduces to the paper's
    bicycle at small slip; load-sensitive mu_i (uneven loads cost total grip). A wheel that
    turns faster or slower than the ground slides partly longitudinally, and its force turns
    towards the longitudinal direction at the cost of lateral force.
Wheel controller (the plant's own low level; `make_lowlevel` is a pass-through). The Go2-W's
    wheels are velocity-controlled: the low level outputs wheel speed targets and the
    firmware PD holds them (15 N m = 174 N at the 0.086 m radius, far above the ~30 N a wheel
    can transmit, so the wheel speed is taken as held exactly). Every step (500 Hz):
        u_R,L = v_cmd +- (w/2) Omega,   Omega = g_psi (chi psi_dot* + k_r (psi_dot* - psi_dot)),
        v_cmd = v_ref + k_v (v_ref - v_x),   v_ref slews towards v* at <= g_ax max|a_x bound|,
    with v* = v_target and psi_dot* = psi_dot_target (the MPC's predicted v_{k+1|k},
    psi_dot_{k+1|k}); g_ax, g_psi the identified delivery gains (params.delivery: a_x on the
    rate of speed change, m_psi on the whole differential, so the under-delivery is kept; the
    yaw feedback wins part of it back: steady psi_dot / psi_dot* = g_psi (chi + k_r) /
    (S + g_psi k_r), S the plant's skid factor, ~0.9 on the L-track); chi =
    fourwheel.skid_factor (a skid-steered robot turns slower than (u_R - u_L)/w: the wheels
    scrub sideways), k_r = fourwheel.yaw_kp, k_v = fourwheel.speed_kp. Wheel-speed limit
    u_max = wheel_speed_max x wheel radius (Unitree's Go2-W URDF: 30.1 rad/s, 2.59 m/s), yaw
    first: the speed goal drops to u_max - (w/2)|Omega| so the outer wheels keep room for the
    differential (the robot slows to turn at top speed), v_cmd >= 0 (no driving backwards;
    an inner wheel may turn backwards in a tight turn). The command's a_x and M_psi are not
    applied: they act only through the predictions v*, psi_dot* they produced in the MPC (the
    loop still logs them), as on the robot, whose low level turns the plan into wheel speeds.
    Outcome: the outer wheels push forward, the inner ones back, all slide along their slip,
    and the moments balance at a steady yaw rate below the kinematic one. Holding the speed
    needs the pair's forces nearly equal and opposite, so the lighter (inner) side's friction
    mu_i N_i caps the yaw moment: unloading the inner wheels (level stance, or leaning out)
    lowers the reachable yaw rate, leaning in raises it -- the mechanism roll control acts
    on. The body runs at the load-weighted wheel speed: with the outer wheels loaded it gains
    some speed in a turn (v - v_cmd ~ LTR (w/2) Omega).
Roll (leg suspension tracking the low level's lean target, physical signs):
    I_x theta_ddot = K (theta_ref - theta) - D theta_dot + m h (a_y cos(theta) + g sin(theta))
    with K = I_x wn^2 + m g h, D = 2 zeta wn I_x, theta_ref clipped to the legs' stroke.
    The paper's eq. (roll) writes the last two terms with the opposite sign (a hanging
    pendulum); on the robot the CG is above the roll axis, gravity tips it further and the
    centrifugal force rolls it OUTWARD (theta > 0 in a left turn, raising LTR). Roll OFF
    (lean target 0) therefore rolls the body slightly outward; roll ON leans it towards the
    low level's lean target (params.plant.lean_source). M_theta is not applied: the legs' suspension realises the lean.
Lift-off and rollover: a wheel whose load would be <= 0 carries none (LTR clipped at +-1) and
    a "lift_off" event is reported once per episode. While the inner wheels are off the
    ground the robot pivots about the outer contact line by a tipping angle phi,
    I_o phi_ddot = m (a_out z_G + g u_G) (overturning moment, = m g w/2 (|LTR| - 1) at
    phi = 0; I_o = I_x + m w^2/4), landing again if the moment reverses; "rollover" when the
    CG passes over the outer contact line (u_G >= 0). (params.plant.rollover_s, the
    bicycle's time-based criterion, is not used.)

Integration at the loop's dt: the tires make (v_x, v_y, r) stiff (slip stiffness C/(m d),
~1000/s at the low-speed guard, beyond explicit Euler at 2 ms), so the three are advanced
together by linearly implicit Euler, (I - dt J) dq = dt f(q), with the 3x3 Jacobian J of the
tire forces, the frame rotation and the wheel controller's feedback (a 500 Hz loop, fast
against the body) solved in closed form; heading, position and roll by semi-implicit Euler.
f = 0 in a steady turn, so steady states are exact. The accelerations a_x, a_y (loads,
telemetry) are those of the step, (F + J dq)/m; the per-wheel fx, fy in the telemetry are
the start-of-step forces. Plain floats and `math` throughout (~12 us a step): a NumPy call
costs more than a whole step.

State as motion capture gives it: z = [x, y, psi, psi_dot, theta, theta_dot, v, beta], with
v = v_x (forward speed of the body), beta = atan2(v_y, v_x), theta the total body roll
(suspension roll plus any tipping), theta < 0 leaning left.
"""

from __future__ import annotations

import math

import numpy as np

from controller.lowlevel.direct import DirectLowLevel
from controller.params import Params
from controller.lowlevel.command import LowLevelCommand
from controller.plants.base import PlantEvent, PlantTelemetry
from controller.plants.tires import combined_slip, load_sensitive_mu, quasi_static_loads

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
        # Per wheel: (x_i, y_i, tire stiffness per newton of load).
        c_f, c_r = p.c_af / n_f0, p.c_ar / n_r0
        self._wheels = ((p.l_f, -0.5 * p.w, c_f), (p.l_f, 0.5 * p.w, c_f),
                        (-p.l_r, -0.5 * p.w, c_r), (-p.l_r, 0.5 * p.w, c_r))
        self._mu, self._k_mu, self._n0 = fw.mu, fw.load_sensitivity, p.m * p.g / 4.0
        self._k_roll = p.i_x * fw.roll_wn**2 + p.m * p.g * p.h
        self._d_roll = 2.0 * fw.roll_zeta * fw.roll_wn * p.i_x
        self._lean_max = fw.lean_max
        self._i_tip = p.i_x + p.m * p.w**2 / 4.0  # about the outer contact line
        # Wheel controller.
        b = params.mpc.bounds
        self._a_slew = params.delivery.a_x * max(b.a_x_max, -b.a_x_min)
        self._k_v = fw.speed_kp
        self._g_psi = params.delivery.m_psi
        self._chi, self._k_r = fw.skid_factor, fw.yaw_kp
        self._u_max = fw.wheel_speed_max * params.go2w.wheel_radius_m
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
        self._v_ref = v  # the wheel controller's speed reference
        self._phi = self._phid = 0.0
        self._side = 1.0
        self._t = 0.0
        self._events.clear()
        self._lifted = [False] * 4
        self.rolled_over = False
        self._loads = (0.0,) * 4
        self._fx = self._fy = self._fmax = self._u = (0.0,) * 4
        self._m_z_wheels = self._v_cmd = self._omega = 0.0
        # CG accelerations feeding the first step's loads: iterate the loads <-> lateral-force
        # loop at the start state, wheels rolling with the ground (no command yet).
        self._ax = self._ay = 0.0
        r = self._r
        free = tuple(self._vx - r * yi for _, yi, _ in self._wheels)
        for _ in range(3):
            self._forces(free, (0.0,) * 4, (0.0,) * 4)

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        s = self._side
        return np.array([self._x, self._y, self._psi, self._r, self._th + s * self._phi,
                         self._thd + s * self._phid, self._vx, math.atan2(self._vy, self._vx)])

    # -- wheel controller ----------------------------------------------------------------

    def _wheel_speeds(self, command: LowLevelCommand, dt: float):
        """Surface speed targets u_i (FR, FL, RR, RL) and their derivatives du_i/dv_x, du_i/dr.

        Speed: the reference v_ref slews towards v* at most at the delivered acceleration bound
        g_ax max|a_x| (the MPC's bounds), so the wheels never brake or drive harder than the
        plan may ask. Wheel-speed limit, yaw first: the speed goal is lowered to u_max -
        (w/2)|Omega| so that the outer wheels keep room for the differential; while v_ref is
        still slewing down to it, the differential takes what the limit leaves.
        """
        vx, r, u_max, half_w = self._vx, self._r, self._u_max, 0.5 * self._w
        psi_dot_t = command.psi_dot_target
        omega = self._g_psi * (self._chi * psi_dot_t + self._k_r * (psi_dot_t - r))  # (u_R - u_L)/w
        om_r = -self._g_psi * self._k_r  # d Omega / dr
        om_v = 0.0  # d Omega / dv_x
        if half_w * abs(omega) >= u_max:
            omega, om_r = math.copysign(u_max / half_w, omega), 0.0
        step = self._a_slew * dt
        goal = min(command.v_target, u_max - half_w * abs(omega))
        self._v_ref = v_ref = self._v_ref + min(max(goal - self._v_ref, -step), step)
        v_cmd = v_ref + self._k_v * (v_ref - vx)
        cv = -self._k_v  # d v_cmd / dv_x
        if v_cmd <= 0.0 or v_cmd >= u_max:  # the common speed does not drive backwards
            v_cmd, cv = min(max(v_cmd, 0.0), u_max), 0.0
        if v_cmd + half_w * abs(omega) > u_max:  # outer wheels at the limit: the differential gives way
            sign = 1.0 if omega > 0.0 else -1.0
            omega, om_r, om_v = sign * (u_max - v_cmd) / half_w, 0.0, -sign * cv / half_w
        self._v_cmd, self._omega = v_cmd, omega
        # u_i = v_cmd - y_i Omega: right wheels (y < 0) faster in a left turn
        wheels = self._wheels
        return ([v_cmd - yi * omega for _, yi, _ in wheels], [cv - yi * om_v for _, yi, _ in wheels],
                [-yi * om_r for _, yi, _ in wheels])

    # -- physics -----------------------------------------------------------------------

    def _forces(self, us, du_dvx, du_dr):
        """Loads and wheel forces at the current state and wheel speeds; updates self._ax, _ay.

        Returns (sum F_x, sum F_y, M_z, J) with J = d(sum F_x, sum F_y, M_z)/d(v_x, v_y, r) as
        nine floats, row-major (the tire part of the implicit step's Jacobian).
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
        if n_fr + n_fl <= 0.0 or n_rr + n_rl <= 0.0:  # one axle off the ground (pitch): the other carries m g
            front = n_fr + n_fl > 0.0
            n_a = (loads[0] + loads[1]) if front else (loads[2] + loads[3])
            k = self._m * self._g / n_a if n_a > 0.0 else 0.0
            loads = (loads[0] * k, loads[1] * k, 0.0, 0.0) if front else (0.0, 0.0, loads[2] * k, loads[3] * k)
        self._ltr_raw = ltr
        self._loads = loads

        vx, vy, r = self._vx, self._vy, self._r
        mu, k_mu, n0, v_guard = self._mu, self._k_mu, self._n0, self._v_guard
        fx_sum = fy_sum = m_z = 0.0
        jxx = jxy = jxr = jyx = jyy = jyr = jmx = jmy = jmr = 0.0
        fxs, fys, fmaxs = [], [], []
        for (xi, yi, c_per_n), n, u, dudv, dudr in zip(self._wheels, loads, us, du_dvx, du_dr):
            vxi, vyi = vx - r * yi, vy + r * xi
            if vxi > v_guard:
                den, dd = vxi, 1.0
            elif vxi < -v_guard:
                den, dd = -vxi, -1.0
            else:
                den, dd = v_guard, 0.0
            kappa, ta = (u - vxi) / den, vyi / den
            f_max = load_sensitive_mu(mu, k_mu, n, n0) * n
            fx, fy, a, b, c, d = combined_slip(kappa, ta, c_per_n * n, f_max)
            fxs.append(fx)
            fys.append(fy)
            fmaxs.append(f_max)
            fx_sum += fx
            fy_sum += fy
            m_z += xi * fy - yi * fx
            # slip derivatives w.r.t. (v_x, v_y, r) (d/dv_x,i of the denominator: dd)
            k_vx = (dudv - 1.0 - kappa * dd) / den
            k_r = (dudr + yi * (1.0 + kappa * dd)) / den
            t_vx = -ta * dd / den
            t_vy = 1.0 / den
            t_r = (xi + ta * yi * dd) / den
            fx_vx, fx_vy, fx_r = a * k_vx + b * t_vx, b * t_vy, a * k_r + b * t_r
            fy_vx, fy_vy, fy_r = c * k_vx + d * t_vx, d * t_vy, c * k_r + d * t_r
            jxx += fx_vx
            jxy += fx_vy
            jxr += fx_r
            jyx += fy_vx
            jyy += fy_vy
            jyr += fy_r
            jmx += xi * fy_vx - yi * fx_vx
            jmy += xi * fy_vy - yi * fx_vy
            jmr += xi * fy_r - yi * fx_r
        self._fx, self._fy, self._fmax = tuple(fxs), tuple(fys), tuple(fmaxs)
        self._ax, self._ay = fx_sum / self._m, fy_sum / self._m
        return fx_sum, fy_sum, m_z, (jxx, jxy, jxr, jyx, jyy, jyr, jmx, jmy, jmr)

    def step(self, command: LowLevelCommand, dt: float) -> None:
        m, i_z = self._m, self._i_z
        us, du_dvx, du_dr = self._wheel_speeds(command, dt)
        self._u = tuple(us)
        fx, fy, m_z, jac = self._forces(us, du_dvx, du_dr)
        self._m_z_wheels = 0.5 * self._w * ((self._fx[0] + self._fx[2]) - (self._fx[1] + self._fx[3]))

        # (v_x, v_y, r) linearly implicit Euler in the body frame: (I - dt J) d = dt f with
        # f = (F_x/m + r v_y, F_y/m - r v_x, M_z/I_z) and J = df/dq (tires, frame rotation,
        # wheel-controller feedback), solved by Cramer's rule.
        vx, vy, r = self._vx, self._vy, self._r
        jxx, jxy, jxr, jyx, jyy, jyr, jmx, jmy, jmr = jac
        f1, f2, f3 = dt * (fx / m + r * vy), dt * (fy / m - r * vx), dt * (m_z / i_z)
        a11, a12, a13 = 1.0 - dt * jxx / m, -dt * (jxy / m + r), -dt * (jxr / m + vy)
        a21, a22, a23 = -dt * (jyx / m - r), 1.0 - dt * jyy / m, -dt * (jyr / m - vx)
        a31, a32, a33 = -dt * jmx / i_z, -dt * jmy / i_z, 1.0 - dt * jmr / i_z
        c11, c12, c13 = a22 * a33 - a23 * a32, a13 * a32 - a12 * a33, a12 * a23 - a13 * a22
        c21, c22, c23 = a23 * a31 - a21 * a33, a11 * a33 - a13 * a31, a13 * a21 - a11 * a23
        c31, c32, c33 = a21 * a32 - a22 * a31, a12 * a31 - a11 * a32, a11 * a22 - a12 * a21
        inv_det = 1.0 / (a11 * c11 + a12 * c21 + a13 * c31)
        d_vx = (c11 * f1 + c12 * f2 + c13 * f3) * inv_det
        d_vy = (c21 * f1 + c22 * f2 + c23 * f3) * inv_det
        d_r = (c31 * f1 + c32 * f2 + c33 * f3) * inv_det
        # the body's acceleration over the step: the forces at its end, F + J dq (what the loads
        # and the telemetry's a_x, a_y see; the per-wheel fx, fy are the start-of-step forces)
        self._ax = (fx + jxx * d_vx + jxy * d_vy + jxr * d_r) / m
        self._ay = (fy + jyx * d_vx + jyy * d_vy + jyr * d_r) / m
        self._vx = vx = vx + d_vx
        self._vy = vy = vy + d_vy
        self._r = r = r + d_r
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
                "wheel_speeds": tuple(self._u),  # surface speed targets u_i [m/s]
                "v_cmd": self._v_cmd, "omega_cmd": self._omega,  # (u_R - u_L) / w [rad/s]
                "tip_angle": self._phi,
            },
        )

    def pop_events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out
