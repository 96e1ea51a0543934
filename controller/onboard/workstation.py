"""The go2w plant with the paper's split (`dds.onboard`): the low level runs on the robot.

The workstation's side of controller.onboard: instead of 16 joint targets at 500 Hz it sends
the MPC's plans (`Plan_`, 10 Hz, each as soon as it is solved: the robot applies the input for
"now" and keeps the last plan while a newer one is late); it still reads the robot's
`LowState_` and the pose for the state, the telemetry and the events, as the off-board plant
does. A run begins with `RunStart_` (the run's parameters, the leg geometry and motor limits
measured here off the MJCF) and waits for the robot's "ready"; it ends with `Control_` "end"
(the robot's soft stop); a stop sends "estop" (damping at once). A guard event from the robot
(its plan timeout, an e-stop, a lost link on board) ends the run as `link_lost` with its words.
"""

from __future__ import annotations

import time

from controller.link.plant import Go2WDDSPlant
from controller.lowlevel.direct import DirectLowLevel
from controller.onboard.msgs import (
    CONTROL_TOPIC,
    GUARD_TOPIC,
    LATCHED_QOS,
    PLAN_TOPIC,
    RELIABLE_QOS,
    RUN_TOPIC,
    Control_,
    Guard_,
    RunStart_,
    plan_msg,
    run_config,
)
from controller.params import Params, to_dict
from controller.plants.base import PlantError, PlantEvent

ESTOP_EVERY_S = 0.02  # a stop repeats its e-stop this often until the run ends (reliable, but cheap)
STOPS = ("plan_timeout", "estop", "stopped", "link_lost")  # guard events that mean the robot stopped


class Go2WOnboardPlant(Go2WDDSPlant):
    name = "go2w"
    onboard = True

    def __init__(self, params: Params = Params(), model_path: str | None = None, seed: int = 0, **kw):
        super().__init__(params, model_path=model_path, seed=seed, **kw)
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        from controller.link.dds import Stream
        from controller.onboard.msgs import Plan_

        self._plan_out = Stream(self._dp, PLAN_TOPIC, Plan_, write=True)
        self._start_out = DataWriter(self._dp, Topic(self._dp, RUN_TOPIC, RunStart_), qos=LATCHED_QOS)
        self._control_out = DataWriter(self._dp, Topic(self._dp, CONTROL_TOPIC, Control_), qos=RELIABLE_QOS)
        self._guard_in = DataReader(self._dp, Topic(self._dp, GUARD_TOPIC, Guard_), qos=RELIABLE_QOS)
        self.run_id = int(time.time() * 1000) % 2**31  # a new id per plant: the robot drives each run once
        self.roll = True
        self.guard_events: list[dict] = []
        self._estop_at = -1.0
        self._plans_sent = 0

    def make_lowlevel(self, params: Params):
        return DirectLowLevel()  # the low level is the robot's: the body command passes through

    def configure(self, run_id: int | None = None, roll: bool | None = None) -> None:
        """The run's id and roll switch as the robot gets them (before reset)."""
        if run_id is not None:
            self.run_id = int(run_id)
        if roll is not None:
            self.roll = bool(roll)

    def _guards(self) -> list[Guard_]:
        got = [g for g in self._guard_in.take(N=64) if isinstance(g, Guard_) and g.run_id == self.run_id]
        for g in got:
            self.guard_events.append({"t": self._t, "kind": g.kind, "detail": g.detail})
        return got

    def reset(self, z0=None) -> None:
        """Send the run's start, wait for the robot's "ready" (it stands itself up) and for the
        streams; PlantError with the robot's words if it refuses or never answers."""
        dp = self.params.dds
        self._reset_episode()
        self._low = self._mocap = None
        self._tick = self._stamp = None
        self._start_out.write(RunStart_(run_id=self.run_id, roll=int(self.roll),
                                        config=run_config(to_dict(self.params), self.geometry, self.tau_max)))
        t0 = time.monotonic()
        deadline = t0 + dp.connect_timeout_s + dp.stand_s + 1.0
        ready = False
        while time.monotonic() < deadline and not (ready and self._low is not None and self._mocap is not None):
            self._raise_if_stopped("the robot's start", t0)
            for g in self._guards():
                if g.kind == "ready":
                    ready = True
                elif g.kind in ("refused",) + STOPS:
                    raise PlantError(f"the robot refused the run: {g.kind}: {g.detail}")
            self._poll()
            time.sleep(0.002)
        if not ready:
            raise PlantError(f"no answer from the robot's on-board process within {deadline - t0:.1f} s "
                             f"({self._where()}): is `rollrace onboard` running on the robot?")
        from controller.plants.pose import quat_to_euler

        self._psi = quat_to_euler(self._mocap.quaternion)[2]
        self._t = 0.0
        self._clock0 = (float(self._stamp), self._stamp_at)
        self.stats["robot_s"] = self.stats["wall_s"] = 0.0

    def send_plan(self, plan, epoch0: float) -> None:
        """A new plan for the robot: its times on the wall clock (epoch0: the run's t = 0)."""
        self._plan_out.write(plan_msg(self.run_id, plan.seq, epoch0 + plan.t, self.params.mpc.dt, plan.U, plan.Z))
        self._plans_sent += 1
        self.stats["plans"] = self._plans_sent

    def step(self, target, dt: float) -> None:
        if self.stop_requested() and time.monotonic() - self._estop_at >= ESTOP_EVERY_S:
            self._estop_at = time.monotonic()
            self._control_out.write(Control_(run_id=self.run_id, kind="estop", stamp=time.time()))
            self.stats["damping"] += 1
        self._t += dt
        self._poll()
        # the robot's words first: after a freeze here the streams look silent too, but what
        # happened is what the robot's guard did
        for g in self._guards():
            if g.kind in STOPS and not self.stop_requested():
                self._events.append(PlantEvent(self._t, "guard", f"{g.kind}: {g.detail}"))
                raise PlantError(f"the robot's guard stopped it: {g.kind}: {g.detail}")
        self._check_link()
        self._check_events()

    def end_run(self) -> None:
        """The robot's soft stop ("end"; an e-stop already damps), and its report."""
        kind = "estop" if self.stop_requested() else "end"
        t0 = time.monotonic()
        ended = False
        while time.monotonic() - t0 < self.params.dds.damping_s + 1.0 and not ended:
            self._control_out.write(Control_(run_id=self.run_id, kind=kind, stamp=time.time()))
            ended = any(g.kind == "ended" for g in self._guards())
            time.sleep(0.02)
