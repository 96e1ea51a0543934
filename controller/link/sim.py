"""A simulated Go2-W behind the robot's DDS interface: what `rollrace robot-sim` runs.

The MuJoCo plant (our model, or any Go2-W MJCF) stepped on the wall clock at the firmware
rate (500 Hz). Each step takes the newest `LowCmd_` on `rt/lowcmd`: a command with a wrong
CRC, head or level flag is dropped and counted (the firmware would ignore it), the motors
then run the PD of the last good command with the actuator torque limits. Each step publishes
a `LowState_` (joint angles, speeds and torques in motor slots 0-15, the trunk IMU, the tire
contact normal forces as `foot_force` [N], `tick` in ms) and every fifth step a `MocapState_`
(100 Hz, the paper's motion-capture rate). Before the first command the robot stands at the
level stance under the model-based low level's own PD gains, as a robot held in a stand mode.

Test hooks (it is our simulator): `freeze_tick()` / `freeze_mocap_stamp()` keep publishing
fresh samples whose LowState `tick` / mocap `stamp` no longer change (a firmware or bridge
repeating itself), `last_cmd` is the newest good command as received, and `stats["damping"]`
counts good commands that only damp (every slot Kp 0, Kd `dds.damping_kd`).
"""

from __future__ import annotations

import threading
import time

import numpy as np

from controller.robot.legs import JointTargets, lean_leg_angles
from controller.params import Params
from controller.link.dds import Stream, participant
from controller.link.msgs import (
    HEAD,
    LEVEL_LOW,
    LOWCMD_TOPIC,
    LOWSTATE_TOPIC,
    MOCAP_TOPIC,
    MODE_PD,
    LowCmd_,
    LowState_,
    MocapState_,
    crc_ok,
)
from controller.plants.mujoco_go2w import MujocoGo2WPlant

N_LEG, N_JOINT = 12, 16
MOCAP_EVERY = 5  # 500 Hz / 5 = 100 Hz


def targets_from_lowcmd(cmd: LowCmd_) -> JointTargets:
    """The PD targets of a command's 16 motor slots (a slot not in PD mode: no torque)."""
    on = np.array([cmd.motor_cmd[i].mode == MODE_PD for i in range(N_JOINT)])
    q = np.array([cmd.motor_cmd[i].q for i in range(N_LEG)], dtype=float)
    qd = np.array([cmd.motor_cmd[i].dq for i in range(N_JOINT)], dtype=float)
    kp = np.array([cmd.motor_cmd[i].kp for i in range(N_JOINT)], dtype=float) * on
    kd = np.array([cmd.motor_cmd[i].kd for i in range(N_JOINT)], dtype=float) * on
    return JointTargets(q_des=q, qd_des=qd * on, kp=kp, kd=kd)


def command_ok(cmd: LowCmd_) -> bool:
    return tuple(cmd.head) == HEAD and cmd.level_flag == LEVEL_LOW and crc_ok(cmd)


class Go2WSimServer:
    def __init__(self, params: Params = Params(), model_path: str | None = None, domain: int = 1,
                 interface: str = "lo", start=(0.0, 0.0, 0.0)):
        self.params = params
        self.plant = MujocoGo2WPlant(params, model_path=model_path)
        z0 = np.zeros(8)
        z0[0], z0[1], z0[2] = start
        self.plant.reset(z0)
        ll = self.plant.make_lowlevel(params)
        self._hold = JointTargets(q_des=lean_leg_angles(0.0, self.plant.geometry, params.model_based.knee_margin),
                                  qd_des=np.zeros(N_JOINT), kp=ll.kp, kd=ll.kd)
        self._target = self._hold
        self.domain, self.interface = domain, interface
        dp = participant(domain, interface)
        self._cmd_in = Stream(dp, LOWCMD_TOPIC, LowCmd_, write=False)
        self._low_out = Stream(dp, LOWSTATE_TOPIC, LowState_, write=True)
        self._mocap_out = Stream(dp, MOCAP_TOPIC, MocapState_, write=True)
        self.stats = {"steps": 0, "commands": 0, "rejected": 0, "late_steps": 0, "damping": 0}
        self.last_cmd: LowCmd_ | None = None
        self._frozen_tick: int | None = None
        self._frozen_stamp: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ one step

    def step(self) -> None:
        """Newest command in, one physics step, state out."""
        cmd = self._cmd_in.newest()
        if cmd is not None:
            if command_ok(cmd):
                self._target = targets_from_lowcmd(cmd)
                self.last_cmd = cmd
                self.stats["commands"] += 1
                if self.is_damping(cmd):
                    self.stats["damping"] += 1
            else:
                self.stats["rejected"] += 1
        p = self.plant
        p.step(self._target, p.model.opt.timestep)
        self.stats["steps"] += 1
        self._low_out.write(self.low_state())
        if self.stats["steps"] % MOCAP_EVERY == 0:
            self._mocap_out.write(self.mocap_state())

    def is_damping(self, cmd: LowCmd_) -> bool:
        """A command that only damps: every one of the 16 slots in PD mode, Kp 0, dq 0 and
        Kd dds.damping_kd (as float32 on the wire)."""
        kd = np.float32(self.params.dds.damping_kd)
        return all(m.mode == MODE_PD and m.kp == 0.0 and m.dq == 0.0 and np.float32(m.kd) == kd
                   for m in cmd.motor_cmd[:N_JOINT])

    def freeze_tick(self) -> None:
        """From now on every LowState carries the tick of this moment (a test hook)."""
        self._frozen_tick = int(round(self.plant.t * 1000)) & 0xFFFFFFFF

    def freeze_mocap_stamp(self) -> None:
        """From now on every MocapState carries the stamp of this moment (a test hook)."""
        self._frozen_stamp = float(self.plant.t)

    def low_state(self) -> LowState_:
        p, d = self.plant, self.plant.data
        q, qd = p.joint_state()
        msg = LowState_()
        for i in range(N_JOINT):
            ms = msg.motor_state[i]
            ms.mode, ms.q, ms.dq, ms.tau_est = MODE_PD, float(q[i]), float(qd[i]), float(p._tau[i])
        b, dv = p.base_q, p.base_v
        quat = d.qpos[b + 3:b + 7]
        rot = d.xmat[p.trunk_body].reshape(3, 3)
        accel = rot.T @ (d.qacc[dv:dv + 3] - p.model.opt.gravity)  # specific force, body frame
        msg.imu_state.quaternion = [float(c) for c in quat]
        msg.imu_state.gyroscope = [float(w) for w in d.qvel[dv + 3:dv + 6]]
        msg.imu_state.accelerometer = [float(a) for a in accel]
        loads = p.wheel_loads()
        msg.foot_force = [int(np.clip(round(f), 0, 32767)) for f in loads]
        msg.tick = int(round(p.t * 1000)) & 0xFFFFFFFF if self._frozen_tick is None else self._frozen_tick
        return msg

    def mocap_state(self) -> MocapState_:
        p, d = self.plant, self.plant.data
        b, dv = p.base_q, p.base_v
        stamp = float(p.t) if self._frozen_stamp is None else self._frozen_stamp
        return MocapState_(stamp=stamp, position=[float(x) for x in d.qpos[b:b + 3]],
                           quaternion=[float(c) for c in d.qpos[b + 3:b + 7]],
                           velocity=[float(v) for v in d.qvel[dv:dv + 3]],
                           angular_velocity=[float(w) for w in d.qvel[dv + 3:dv + 6]])

    # ------------------------------------------------------------------ the wall clock

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None) -> dict:
        """Step on the wall clock until `duration_s` passes or `stop` is set; returns the stats
        and "kept_up": the simulated seconds per wall-clock second it managed (a step behind
        the clock is followed at once by the next, so a loaded machine shows as < 1)."""
        stop = stop or self._stop
        dt = self.plant.model.opt.timestep
        t0 = time.monotonic()
        k = 0
        while not stop.is_set() and (duration_s is None or k * dt < duration_s):
            self.step()
            k += 1
            ahead = t0 + k * dt - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
            elif ahead < -0.01:
                self.stats["late_steps"] += 1
        wall = time.monotonic() - t0
        return {**self.stats, "kept_up": k * dt / wall if wall > 0 else 1.0}

    def start(self) -> "Go2WSimServer":
        """Run in a background thread (tests); `stop()` ends it."""
        self._stop.clear()
        self._thread = threading.Thread(target=self.run, name="go2w-sim", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
