"""The real Go2-W over DDS (or anything that speaks its low-level interface: `rollrace robot-sim`).

The plant is the robot's side of the loop: `step` sends the low level's 16 joint targets as a
signed `LowCmd_` on `rt/lowcmd` (500 Hz: the same targets repeated between the 50 Hz
updates; the firmware runs the PD), and reads the newest `LowState_` (joint angles and
speeds, IMU, foot forces) and `MocapState_` (the trunk's pose and twist from motion capture).
  * state z: from motion capture (controller.plants.pose.trunk_state), as on the paper's track;
  * telemetry: wheel loads from `foot_force` when the robot reports them (LTR from the loads),
    else LTR from the paper's formula with the IMU's lateral acceleration and the mocap roll;
  * events: "rollover" past the roll/pitch limit, "lift_off" per wheel as the MuJoCo plant;
    a LowState or mocap stream that is silent, or whose content stops changing (the LowState
    `tick`, the mocap `stamp`: a bridge or firmware repeating its last sample), for
    `dds.state_timeout_s` raises PlantError (the loop ends the run as "link_lost" and the robot
    gets the soft stop).
Every command is clamped before it is signed (`safe_command`): leg position targets to the
model's joint ranges (the MJCF's jnt_range, LegGeometry), wheel speed targets to
`go2w.wheel_speed_max_rad_s`, feed-forward torques to the motors' limits, Kp/Kd to the upper
ends of controller.run_inputs.SAFETY_RANGES (wheels: Kp 0, they are speed-controlled); a
non-finite target becomes the damping command. `stats["clamped"]` counts clamped commands.
Runs on the wall clock only. `reset` does not move the robot anywhere: it waits for the two
streams, then brings the legs from where they are to the level stance over `dds.stand_s`
(wheels damped), and the run starts from the measured state (`standing_start`). `end_run`
sends damping-only commands (Kp 0, Kd `dds.damping_kd`) for `dds.damping_s`.
The robot's clock against the wall clock: `stats["robot_s"]` / `stats["wall_s"]` are how far
the mocap stamps moved and how much wall time passed since the run began (`kept_up()`, their
ratio): a simulated robot on a loaded machine falls behind the wall clock (the controller is not
to blame), a motion-capture bridge that lags shows the same.
Stop: `bind_stop(event)` (anything with is_set(), the run's stop event) or `request_stop()`.
A stop while `reset` waits for the robot or stands it up damps at once (`dds.damping_s`) and
raises LinkStopped (a PlantError); so does any other failure inside reset (no robot, link lost
during stand-up). A stop during the run makes `step` send damping instead of the target until
the loop ends the run and calls `end_run`.

The real robot must be in low-level mode first (Unitree's sport mode released); this plant
does not switch modes.
"""

from __future__ import annotations

import math
import time

import numpy as np

from controller.lowlevel.factory import LowLevel, make_lowlevel
from controller.robot.legs import N_LEG, N_JOINT, JointTargets, LegGeometry, lean_leg_angles
from controller.model import ltr
from controller.params import Params
from controller.plants.base import LiftOffWatch, PlantError, PlantEvent, PlantTelemetry
from controller.link.dds import Stream, participant
from controller.link.msgs import (
    LOWCMD_TOPIC,
    LOWSTATE_TOPIC,
    MOCAP_TOPIC,
    LowCmd_,
    LowState_,
    MocapState_,
    damping_cmd,
    lowcmd_from_targets,
)
from controller.plants.pose import heading_lateral_accel, quat_to_euler, trunk_state
from controller.policy.sensing import rotate_into_body
from controller.run_inputs import SAFETY_RANGES


class LinkStopped(PlantError):
    """A stop request ended `reset` (connect or stand-up); the robot got the damping command."""


def gain_limits() -> tuple[np.ndarray, np.ndarray]:
    """(kp_max, kd_max) per motor slot, SDK order: the upper ends of the run's safety ranges
    (controller.run_inputs.SAFETY_RANGES); the wheels are speed-controlled, so their Kp is 0."""
    kp, kd = np.zeros(N_JOINT), np.zeros(N_JOINT)
    hi = {k: v[1] for k, v in SAFETY_RANGES.items()}
    kp[0:N_LEG:3], kd[0:N_LEG:3] = hi["model_based.kp_hip"], hi["model_based.kd_hip"]
    for j in (1, 2):
        kp[j:N_LEG:3], kd[j:N_LEG:3] = hi["model_based.kp_leg"], hi["model_based.kd_leg"]
    kd[N_LEG:] = hi["model_based.kd_wheel"]
    return kp, kd


class Go2WDDSPlant:
    name = "go2w"
    realtime_only = True
    standing_start = True

    def __init__(self, params: Params = Params(), model_path: str | None = None, seed: int = 0,
                 domain: int | None = None, interface: str | None = None, stop=None,
                 robot: tuple[LegGeometry, np.ndarray] | None = None, mocap=None):
        self.params = params
        dp = params.dds
        self.domain = dp.domain if domain is None else int(domain)
        self.interface = dp.interface if interface is None else interface
        if robot is None:  # the robot's geometry and motor limits, read off its MJCF
            from controller.robot import go2w_model as gm

            model = gm.load_model(model_path, params.go2w)
            robot = (LegGeometry.from_model(model, params.go2w.stance), gm.torque_limits(model))
        # `robot` given: measured elsewhere (the on-board side gets it from the workstation, and
        # needs no MuJoCo)
        self.geometry, self.tau_max = robot[0], np.asarray(robot[1], dtype=float)
        self.mass = self.geometry.mass
        # the clamps of every command (safe_command)
        self.q_lower, self.q_upper = np.asarray(self.geometry.leg_lower), np.asarray(self.geometry.leg_upper)
        self.wheel_speed_max = float(params.go2w.wheel_speed_max_rad_s)
        self.kp_max, self.kd_max = gain_limits()
        self._stop_bound = stop  # the run's stop event (bind_stop), or None
        self._stop_asked = False  # request_stop()
        self._dp = participant(self.domain, self.interface)
        self._cmd = Stream(self._dp, LOWCMD_TOPIC, LowCmd_, write=True)
        self._low_in = Stream(self._dp, LOWSTATE_TOPIC, LowState_, write=False)
        # the pose: our MocapState_ topic, or a feed (controller.link.mocap_feed: NatNet or a ROS 2
        # pose through the estimator) that gives the same samples; opened from dds.mocap if not given
        if mocap is None and dp.mocap != "dds":
            from controller.link.mocap_feed import MocapFeed

            mocap = MocapFeed.open(dp.mocap, timeout_s=dp.connect_timeout_s, domain=self.domain,
                                   interface=self.interface)
        self._mocap_in = mocap if mocap is not None else Stream(self._dp, MOCAP_TOPIC, MocapState_, write=False)
        self._mocap_what = "mocap on " + (MOCAP_TOPIC if mocap is None else mocap.where())
        self._low: LowState_ | None = None
        self._mocap: MocapState_ | None = None
        self._low_at = self._mocap_at = -math.inf  # monotonic time each stream last spoke
        self._tick: int | None = None  # the newest LowState tick, and since when it has this value
        self._stamp: float | None = None  # the newest mocap stamp, likewise
        self._tick_at = self._stamp_at = -math.inf
        self._a_alpha = min(1.0, params.plant.dt / max(params.mujoco.accel_filter_s, 1e-9))
        self._t = 0.0
        self._psi = 0.0
        self._reset_episode()

    def _reset_episode(self) -> None:
        self._events: list[PlantEvent] = []
        self.rolled_over = False
        self._lift = LiftOffWatch.from_params(self.params.mujoco)
        self._a_lat = 0.0
        self._steps = 0
        self._target: JointTargets | None = None
        self._msg: LowCmd_ | None = None
        self.stats = {"commands": 0, "states": 0, "mocap": 0, "clamped": 0, "damping": 0}
        self._clock0: tuple[float, float] | None = None  # (mocap stamp, monotonic) when the run began
        self._unsafe_seen = False

    # ------------------------------------------------------------------ stop

    def bind_stop(self, stop) -> None:
        """Honour `stop` (anything with is_set(), e.g. the run's threading.Event) from now on:
        in reset's connect wait and stand-up, and in step."""
        self._stop_bound = stop

    def request_stop(self) -> None:
        """Ask for a stop from any thread (as a set stop event): reset aborts with damping, step
        damps. It holds, for this run and the next, until clear_stop()."""
        self._stop_asked = True

    def clear_stop(self) -> None:
        self._stop_asked = False

    def stop_requested(self) -> bool:
        return self._stop_asked or (self._stop_bound is not None and bool(self._stop_bound.is_set()))

    # ------------------------------------------------------------------ link

    def _poll(self) -> None:
        now = time.monotonic()
        low = self._low_in.newest()
        if low is not None:
            self._low, self._low_at = low, now
            self.stats["states"] += 1
            if low.tick != self._tick:
                self._tick, self._tick_at = low.tick, now
            if hasattr(self._mocap_in, "imu"):  # the estimator fuses the IMU's rates
                self._mocap_in.imu(low.imu_state.gyroscope, now)
            # the lateral acceleration, low-passed once per IMU sample (the robot streams at 500 Hz)
            a_lat = heading_lateral_accel(low.imu_state.quaternion, low.imu_state.accelerometer)
            self._a_lat += self._a_alpha * (a_lat - self._a_lat)
        mocap = self._mocap_in.newest()
        if mocap is not None:
            self._mocap, self._mocap_at = mocap, now
            self.stats["mocap"] += 1
            if mocap.stamp != self._stamp:
                self._stamp, self._stamp_at = mocap.stamp, now
                if self._clock0 is not None:
                    self.stats["robot_s"] = round(mocap.stamp - self._clock0[0], 4)
                    self.stats["wall_s"] = round(now - self._clock0[1], 4)

    def _where(self) -> str:
        return f"DDS domain {self.domain}" + (f", interface {self.interface}" if self.interface else "")

    def _check_link(self) -> None:
        """PlantError if a stream has been silent, or its content frozen, for dds.state_timeout_s."""
        limit = self.params.dds.state_timeout_s
        now = time.monotonic()
        for what, at in (("LowState on " + LOWSTATE_TOPIC, self._low_at), (self._mocap_what, self._mocap_at)):
            if now - at > limit:
                raise PlantError(f"robot link lost: no {what} for {now - at:.2f} s ({self._where()})")
        # Samples still arrive but say nothing new: a firmware or bridge repeating its last state.
        for what, value, at in ((f"LowState tick frozen at {self._tick}", self._tick, self._tick_at),
                                (f"mocap stamp frozen at {self._stamp!r}", self._stamp, self._stamp_at)):
            if value is not None and now - at > limit:
                raise PlantError(f"robot link lost: {what} for {now - at:.2f} s while samples still arrive "
                                 f"({self._where()})")

    def _send(self, msg: LowCmd_) -> None:
        """The wire: every command the plant builds comes through safe_command or damping()."""
        self._cmd.write(msg)
        self.stats["commands"] += 1

    def damping(self) -> LowCmd_:
        """The soft stop's command: every joint damped with dds.damping_kd (clamped), Kp 0."""
        return damping_cmd(float(np.min(np.minimum(self.params.dds.damping_kd, self.kd_max))))

    def safe_command(self, q_des, qd_des, kp, kd, tau_ff=None) -> LowCmd_:
        """A signed command of the given targets inside the robot's limits (see the module's
        docstring); a non-finite value anywhere gives the damping command."""
        q = np.asarray(q_des, dtype=float)
        qd, kp, kd = (np.asarray(a, dtype=float) for a in (qd_des, kp, kd))
        tau = np.zeros(N_JOINT) if tau_ff is None else np.asarray(tau_ff, dtype=float)
        if not all(np.all(np.isfinite(a)) for a in (q, qd, kp, kd, tau)):
            if not self._unsafe_seen:
                self._unsafe_seen = True
                self._events.append(PlantEvent(self._t, "unsafe_target", "a non-finite joint target: damping sent"))
            self.stats["clamped"] += 1
            return self.damping()
        q_c = np.clip(q, self.q_lower, self.q_upper)
        qd_c = qd.copy()
        qd_c[N_LEG:] = np.clip(qd[N_LEG:], -self.wheel_speed_max, self.wheel_speed_max)
        kp_c, kd_c = np.clip(kp, 0.0, self.kp_max), np.clip(kd, 0.0, self.kd_max)
        tau_c = np.clip(tau, -self.tau_max, self.tau_max)
        if not (np.array_equal(q_c, q) and np.array_equal(qd_c, qd) and np.array_equal(kp_c, kp)
                and np.array_equal(kd_c, kd) and np.array_equal(tau_c, tau)):
            self.stats["clamped"] += 1
        return lowcmd_from_targets(q_c, qd_c, kp_c, kd_c, tau_c)

    def _damp_for(self, seconds: float) -> None:
        """The damping command at the command rate for `seconds` (at least once)."""
        msg = self.damping()
        for _ in range(max(1, int(round(seconds / self.params.plant.dt)))):
            self._send(msg)
            self.stats["damping"] += 1
            time.sleep(self.params.plant.dt)

    # ------------------------------------------------------------------ the plant interface

    def make_lowlevel(self, params: Params) -> LowLevel:
        return make_lowlevel(params, self.geometry, self.tau_max)

    def reset(self, z0=None) -> None:
        """Wait for the robot's streams, then stand it at the level stance (z0 is not used: a
        real robot starts where it stands). A stop request or any failure on the way (no robot,
        link lost during stand-up) sends the damping command for dds.damping_s, then raises
        (LinkStopped for a stop, PlantError for the link)."""
        dp = self.params.dds
        self._reset_episode()
        self._low = self._mocap = None
        self._tick = self._stamp = None
        try:
            self._connect(dp.connect_timeout_s)
            _, _, yaw = quat_to_euler(self._mocap.quaternion)
            self._psi = yaw
            self._stand(dp.stand_s)
        except BaseException:
            self._damp_for(dp.damping_s)
            raise
        self._t = 0.0
        self._clock0 = (float(self._stamp), self._stamp_at)
        self.stats["robot_s"] = self.stats["wall_s"] = 0.0

    def _raise_if_stopped(self, during: str, t0: float) -> None:
        if self.stop_requested():
            raise LinkStopped(f"stop requested during {during} after {time.monotonic() - t0:.2f} s ({self._where()}): "
                              "the robot got the damping command")

    def _connect(self, timeout_s: float) -> None:
        t0 = time.monotonic()
        deadline = t0 + timeout_s
        while (self._low is None or self._mocap is None) and time.monotonic() < deadline:
            self._raise_if_stopped("connect (waiting for the robot's streams)", t0)
            self._poll()
            time.sleep(0.002)
        self._raise_if_stopped("connect (waiting for the robot's streams)", t0)
        missing = [w for w, v in (("LowState on " + LOWSTATE_TOPIC, self._low), (self._mocap_what, self._mocap))
                   if v is None]
        if missing:
            raise PlantError(f"no {' and no '.join(missing)} within {timeout_s:.1f} s ({self._where()}): "
                             "is the robot on and in low-level mode, and the mocap bridge (or `rollrace robot-sim`) running?")

    def _stand(self, seconds: float) -> None:
        """Legs from the measured angles to the level stance in a straight line in joint space;
        the link is checked (silence, frozen content) and a stop honoured at every command."""
        ll = self.make_lowlevel(self.params)
        q0, _ = self.joint_state()
        goal = lean_leg_angles(0.0, self.geometry, self.params.model_based.knee_margin)
        n = max(1, int(round(seconds / self.params.plant.dt)))
        qd = np.zeros(N_JOINT)
        t0 = time.monotonic()
        for k in range(1, n + 1):
            self._raise_if_stopped("stand-up", t0)
            a = k / n
            q = (1 - a) * q0[:N_LEG] + a * goal
            self._send(self.safe_command(q, qd, ll.kp, ll.kd))
            time.sleep(self.params.plant.dt)
            self._poll()
            self._check_link()

    def step(self, target: JointTargets, dt: float) -> None:
        if not isinstance(target, JointTargets):
            raise TypeError(f"the go2w plant takes JointTargets from its low level, got {type(target).__name__}")
        if self.stop_requested():  # stopping: damping at once, until the loop ends the run
            if self._target is not None or self._msg is None:
                self._target, self._msg = None, self.damping()
        elif target is not self._target:  # a new 50 Hz target: clamp and sign it once, send it until the next
            self._target = target
            self._msg = self.safe_command(target.q_des, target.qd_des, target.kp, target.kd)
        if self._steps % max(1, self.params.dds.cmd_every) == 0:
            self._send(self._msg)
        self._steps += 1
        self._t += dt
        self._poll()
        self._check_link()
        self._check_events()

    def close(self) -> None:
        """Close a motion-capture feed this plant opened (the DDS streams go with the process)."""
        close = getattr(self._mocap_in, "close", None)
        if close is not None:
            close()

    def end_run(self) -> None:
        """Soft stop: damping only, for damping_s (whatever ended the run, a stop included)."""
        self._damp_for(self.params.dds.damping_s)

    # ------------------------------------------------------------------ measurements

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        m = self._mocap
        z = trunk_state(m.position, m.quaternion, m.velocity, m.angular_velocity, self._psi)
        self._psi = float(z[2])
        return z

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        ms = self._low.motor_state
        return (np.array([ms[i].q for i in range(N_JOINT)], dtype=float),
                np.array([ms[i].dq for i in range(N_JOINT)], dtype=float))

    def body_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """(lin_vel_b, ang_vel_b) of the trunk in its own frame: the mocap's world velocity
        rotated by the mocap orientation, and the IMU's gyro (body frame)."""
        m = self._mocap
        gyro = np.asarray(self._low.imu_state.gyroscope, dtype=float)
        return rotate_into_body(m.quaternion, m.velocity), gyro

    def wheel_loads(self) -> np.ndarray | None:
        f = np.asarray(self._low.foot_force, dtype=float)
        return f if np.max(f) >= self.params.dds.foot_force_min_n else None

    def kept_up(self) -> float | None:
        """The robot's seconds per wall-clock second since the run began (None before it has
        run for a tenth of a second)."""
        wall = self.stats.get("wall_s", 0.0)
        return self.stats.get("robot_s", 0.0) / wall if wall >= 0.1 else None

    def _check_events(self) -> None:
        mp = self.params.mujoco  # the same event limits as the simulated robot
        roll, pitch, _ = quat_to_euler(self._mocap.quaternion)
        if not self.rolled_over and (abs(roll) > mp.rollover_angle_rad or abs(pitch) > mp.rollover_angle_rad):
            self.rolled_over = True
            self._events.append(PlantEvent(self._t, "rollover", f"roll {roll:+.2f} rad, pitch {pitch:+.2f} rad"))
        speed = math.hypot(self._mocap.velocity[0], self._mocap.velocity[1])
        self._events += self._lift.update(self._t, self.wheel_loads(), speed)

    def telemetry(self) -> PlantTelemetry:
        z = self.state
        loads = self.wheel_loads()
        a_y = float(self._a_lat)
        formula = float(ltr(a_y, z[4], self.params.vehicle))
        if loads is not None and np.sum(loads) > 0:
            ltr_meas = float(((loads[0] + loads[2]) - (loads[1] + loads[3])) / np.sum(loads))
        else:
            ltr_meas = formula
        extra = {"ltr_formula": formula, "link": dict(self.stats)}
        return PlantTelemetry(a_y=a_y, ltr=ltr_meas, extra=extra,
                              wheel_loads=None if loads is None else tuple(float(x) for x in loads))

    def pop_events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out
