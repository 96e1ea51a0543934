"""The real Go2-W over DDS (or anything that speaks its low-level interface: `rollrace robot-sim`).

The plant is the robot's side of the loop: `step` sends the low level's 16 joint targets as a
signed `LowCmd_` on `rt/lowcmd` (500 Hz: the same targets repeated between the 50 Hz
updates; the firmware runs the PD), and reads the newest `LowState_` (joint angles and
speeds, IMU, foot forces) and `MocapState_` (the trunk's pose and twist from motion capture).
  * state z: from motion capture (controller.plants.pose.trunk_state), as on the paper's track;
  * telemetry: wheel loads from `foot_force` when the robot reports them (LTR from the loads),
    else LTR from the paper's formula with the IMU's lateral acceleration and the mocap roll;
  * events: "rollover" past the roll/pitch limit, "lift_off" per wheel as the MuJoCo plant;
    a LowState or mocap stream silent for `dds.state_timeout_s` raises PlantError (the loop
    ends the run as "link_lost" and the robot gets the soft stop).
Runs on the wall clock only. `reset` does not move the robot anywhere: it waits for the two
streams, then brings the legs from where they are to the level stance over `dds.stand_s`
(wheels damped), and the run starts from the measured state (`standing_start`). `end_run`
sends damping-only commands (Kp 0, Kd `dds.damping_kd`) for `dds.damping_s`.

The real robot must be in low-level mode first (Unitree's sport mode released); this plant
does not switch modes.
"""

from __future__ import annotations

import math
import time

import numpy as np

from controller.lowlevel.model_based import JointTargets, LegGeometry, ModelBasedLowLevel, lean_leg_angles
from controller.model import ltr
from controller.params import Params
from controller.plants import go2w_model as gm
from controller.plants.base import PlantError, PlantEvent, PlantTelemetry
from controller.plants.dds import Stream, participant
from controller.plants.go2w_msgs import (
    LOWCMD_TOPIC, LOWSTATE_TOPIC, MOCAP_TOPIC, LowCmd_, LowState_, MocapState_, damping_cmd, lowcmd_from_targets,
)
from controller.plants.mujoco_go2w import lift_off_watch
from controller.plants.pose import heading_lateral_accel, quat_to_euler, trunk_state

N_LEG, N_JOINT = 12, 16


class Go2WDDSPlant:
    name = "go2w"
    realtime_only = True
    standing_start = True

    def __init__(self, params: Params = Params(), model_path: str | None = None, seed: int = 0,
                 domain: int | None = None, interface: str | None = None):
        self.params = params
        dp = params.dds
        self.domain = dp.domain if domain is None else int(domain)
        self.interface = dp.interface if interface is None else interface
        model = gm.load_model(model_path, params.go2w)  # the robot's geometry and motor limits
        self.geometry = LegGeometry.from_model(model, params.go2w.stance)
        self.tau_max = gm.torque_limits(model)
        self.mass = gm.total_mass(model)
        self._dp = participant(self.domain, self.interface)
        self._cmd = Stream(self._dp, LOWCMD_TOPIC, LowCmd_, write=True)
        self._low_in = Stream(self._dp, LOWSTATE_TOPIC, LowState_, write=False)
        self._mocap_in = Stream(self._dp, MOCAP_TOPIC, MocapState_, write=False)
        self._low: LowState_ | None = None
        self._mocap: MocapState_ | None = None
        self._low_at = self._mocap_at = -math.inf  # monotonic time each stream last spoke
        self._a_alpha = min(1.0, params.plant.dt / max(params.mujoco.accel_filter_s, 1e-9))
        self._t = 0.0
        self._psi = 0.0
        self._reset_episode()

    def _reset_episode(self) -> None:
        self._events: list[PlantEvent] = []
        self.rolled_over = False
        self._lift = lift_off_watch(self.params)
        self._a_lat = 0.0
        self._steps = 0
        self._target: JointTargets | None = None
        self._msg: LowCmd_ | None = None
        self.stats = {"commands": 0, "states": 0, "mocap": 0}

    # ------------------------------------------------------------------ link

    def _poll(self) -> None:
        now = time.monotonic()
        low = self._low_in.newest()
        if low is not None:
            self._low, self._low_at = low, now
            self.stats["states"] += 1
            # the lateral acceleration, low-passed once per IMU sample (the robot streams at 500 Hz)
            a_lat = heading_lateral_accel(low.imu_state.quaternion, low.imu_state.accelerometer)
            self._a_lat += self._a_alpha * (a_lat - self._a_lat)
        mocap = self._mocap_in.newest()
        if mocap is not None:
            self._mocap, self._mocap_at = mocap, now
            self.stats["mocap"] += 1

    def _where(self) -> str:
        return f"DDS domain {self.domain}" + (f", interface {self.interface}" if self.interface else "")

    def _check_link(self) -> None:
        limit = self.params.dds.state_timeout_s
        now = time.monotonic()
        for what, at in (("LowState on " + LOWSTATE_TOPIC, self._low_at), ("mocap on " + MOCAP_TOPIC, self._mocap_at)):
            if now - at > limit:
                raise PlantError(f"robot link lost: no {what} for {now - at:.2f} s ({self._where()})")

    def _send(self, msg: LowCmd_) -> None:
        self._cmd.write(msg)
        self.stats["commands"] += 1

    # ------------------------------------------------------------------ the plant interface

    def make_lowlevel(self, params: Params) -> ModelBasedLowLevel:
        return ModelBasedLowLevel(params, self.geometry, self.tau_max)

    def reset(self, z0=None) -> None:
        """Wait for the robot's streams, then stand it at the level stance (z0 is not used: a
        real robot starts where it stands)."""
        dp = self.params.dds
        self._reset_episode()
        self._low = self._mocap = None
        deadline = time.monotonic() + dp.connect_timeout_s
        while (self._low is None or self._mocap is None) and time.monotonic() < deadline:
            self._poll()
            time.sleep(0.002)
        missing = [w for w, v in (("LowState on " + LOWSTATE_TOPIC, self._low), ("mocap on " + MOCAP_TOPIC, self._mocap))
                   if v is None]
        if missing:
            raise PlantError(f"no {' and no '.join(missing)} within {dp.connect_timeout_s:.1f} s ({self._where()}): "
                             "is the robot on and in low-level mode, and the mocap bridge (or `rollrace robot-sim`) running?")
        _, _, yaw = quat_to_euler(self._mocap.quaternion)
        self._psi = yaw
        self._stand(dp.stand_s)
        self._t = 0.0

    def _stand(self, seconds: float) -> None:
        """Legs from the measured angles to the level stance in a straight line in joint space."""
        ll = self.make_lowlevel(self.params)
        q0, _ = self.joint_state()
        goal = lean_leg_angles(0.0, self.geometry, self.params.model_based.knee_margin)
        n = max(1, int(round(seconds / self.params.plant.dt)))
        qd = np.zeros(N_JOINT)
        for k in range(1, n + 1):
            a = k / n
            q = (1 - a) * q0[:N_LEG] + a * goal
            self._send(lowcmd_from_targets(q, qd, ll.kp, ll.kd))
            time.sleep(self.params.plant.dt)
            self._poll()
        self._check_link()

    def step(self, target: JointTargets, dt: float) -> None:
        if not isinstance(target, JointTargets):
            raise TypeError(f"the go2w plant takes JointTargets from its low level, got {type(target).__name__}")
        if target is not self._target:  # a new 50 Hz target: sign it once, send it until the next
            self._target = target
            self._msg = lowcmd_from_targets(target.q_des, target.qd_des, target.kp, target.kd)
        if self._steps % max(1, self.params.dds.cmd_every) == 0:
            self._send(self._msg)
        self._steps += 1
        self._t += dt
        self._poll()
        self._check_link()
        self._check_events()

    def end_run(self) -> None:
        """Soft stop: damping only, for damping_s."""
        dp = self.params.dds
        msg = damping_cmd(dp.damping_kd)
        for _ in range(max(1, int(round(dp.damping_s / self.params.plant.dt)))):
            self._send(msg)
            time.sleep(self.params.plant.dt)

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

    def wheel_loads(self) -> np.ndarray | None:
        f = np.asarray(self._low.foot_force, dtype=float)
        return f if np.max(f) >= self.params.dds.foot_force_min_n else None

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
