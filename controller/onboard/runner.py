"""`rollrace onboard`: the loop on the robot's computer.

It waits for a run's start (`RunStart_`), stands the robot up, then ticks at the plant rate
(500 Hz, `plant.dt`): the newest `LowState_` and pose in, the newest plan's input for "now"
through the 50 Hz low level (the run's: the shipped policy or the model-based one), `LowCmd_` out
on the robot's own interface, through the same clamps as the off-board link
(controller.link.plant.Go2WDDSPlant, which this reuses with the geometry the workstation sent).
The guard (controller.onboard.guard) decides when the robot may move; every guard event is
published on `rt/rollrace/onboard/guard` and logged. The plan's age is judged on its arrival here (a
clock offset between the two computers cannot trip it); which input is "now" uses the plan's
stamp (the clocks must be synchronised, as for the mocap stamps).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controller.link.dds import Stream, participant
from controller.lowlevel.command import LowLevelCommand, body_command
from controller.lowlevel.factory import make_lowlevel
from controller.model import V
from controller.params import with_overrides
from controller.onboard import guard as gd
from controller.onboard.msgs import (
    CONTROL_TOPIC,
    GUARD_TOPIC,
    LATCHED_QOS,
    PLAN_TOPIC,
    RELIABLE_QOS,
    RUN_TOPIC,
    Control_,
    Guard_,
    Plan_,
    RunStart_,
    plan_of,
    read_config,
)
from controller.plants.base import PlantError

HOLD = LowLevelCommand()  # before the first plan: stand still, level


@dataclass
class RunReport:
    """What one run on board did: its end, the guard events, the plans' arrival figures."""

    run_id: int
    end: str = ""
    events: list[dict] = field(default_factory=list)
    plan_ages_ms: list[float] = field(default_factory=list)  # arrival - stamp, per new plan
    plan_gaps_ms: list[float] = field(default_factory=list)  # between new plans' arrivals
    refused_plans: int = 0
    ticks: int = 0

    def summary(self) -> dict:
        def pct(xs, q):
            return round(float(np.percentile(xs, q)), 2) if xs else None

        return {"run_id": self.run_id, "end": self.end, "plans": len(self.plan_ages_ms),
                "plan_age_ms": {"median": pct(self.plan_ages_ms, 50), "p99": pct(self.plan_ages_ms, 99)},
                "plan_gap_ms": {"median": pct(self.plan_gaps_ms, 50), "p99": pct(self.plan_gaps_ms, 99)},
                "refused_plans": self.refused_plans, "ticks": self.ticks}


class Onboard:
    """The robot side. `serve()` runs runs one after another until `stop()`."""

    def __init__(self, domain: int = 0, interface: str = "", log: Callable[[str], None] = print,
                 robot_domain: int | None = None, robot_interface: str | None = None, mocap: str = "dds"):
        """`domain`/`interface`: the link to the workstation (plans, controls, guard events);
        `robot_domain`/`robot_interface`: the robot's own bus (LowState_, LowCmd_, the pose), by
        default the same. When they differ the robot's state and pose are relayed to the link
        (LowState_ at 50 Hz, the pose as it comes), so the workstation sees the robot through
        this process only, as over the robot's WiFi. `mocap`: where the robot reads its pose
        (a --mocap source as seen from the robot; the run's own dds.mocap is the workstation's)."""
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        self.domain, self.interface, self.log, self.mocap = domain, interface, log, mocap
        self.robot_domain = domain if robot_domain is None else int(robot_domain)
        self.robot_interface = interface if robot_interface is None else robot_interface
        self.dp = participant(domain, interface)
        self._relay = None
        if (self.robot_domain, self.robot_interface) != (domain, interface):
            from controller.link.msgs import LOWSTATE_TOPIC, MOCAP_TOPIC, LowState_, MocapState_

            self._relay = (Stream(self.dp, LOWSTATE_TOPIC, LowState_, write=True),
                           Stream(self.dp, MOCAP_TOPIC, MocapState_, write=True))
        self._plans = Stream(self.dp, PLAN_TOPIC, Plan_, write=False)
        self._starts = DataReader(self.dp, Topic(self.dp, RUN_TOPIC, RunStart_), qos=LATCHED_QOS)
        self._controls = DataReader(self.dp, Topic(self.dp, CONTROL_TOPIC, Control_), qos=RELIABLE_QOS)
        self._guard = DataWriter(self.dp, Topic(self.dp, GUARD_TOPIC, Guard_), qos=RELIABLE_QOS)
        self._stopping = False
        self.done_runs: set[int] = set()  # a run is driven once: a repeated start is ignored
        self.reports: list[RunReport] = []

    def stop(self) -> None:
        self._stopping = True

    def _say(self, run_id: int, kind: str, detail: str = "", report: RunReport | None = None) -> None:
        now = time.time()
        self._guard.write(Guard_(run_id=run_id, kind=kind, stamp=now, detail=detail))
        if report is not None:
            report.events.append({"t": now, "kind": kind, "detail": detail})
        self.log(f"onboard: run {run_id}: {kind}" + (f" ({detail})" if detail else ""))

    def _next_start(self) -> RunStart_ | None:
        got = [s for s in self._starts.take(N=16) if isinstance(s, RunStart_)]
        fresh = [s for s in got if s.run_id not in self.done_runs]
        return fresh[-1] if fresh else None

    def serve(self, max_runs: int | None = None) -> None:
        """Wait for run starts and drive each; returns after `max_runs` runs or stop()."""
        runs = 0
        while not self._stopping and (max_runs is None or runs < max_runs):
            start = self._next_start()
            if start is None:
                self._controls.take(N=64)  # nothing to stop: controls of no run are spent
                time.sleep(0.01)
                continue
            self.done_runs.add(start.run_id)
            self.reports.append(self.drive(start))
            runs += 1

    def drive(self, start: RunStart_) -> RunReport:
        """One run: stand up, follow plans under the guard, end with the soft stop or damping."""
        from controller.link.plant import Go2WDDSPlant

        report = RunReport(start.run_id)
        try:
            params, geometry, tau_max = read_config(start.config)
        except ValueError as exc:
            report.end = "refused"
            self._say(start.run_id, "refused", str(exc), report)
            return report
        try:
            params = with_overrides(params, {"dds": {"mocap": self.mocap}})
            plant = Go2WDDSPlant(params, domain=self.robot_domain, interface=self.robot_interface,
                                 robot=(geometry, tau_max))
        except Exception as exc:  # noqa: BLE001 - a pose source that does not answer, told
            report.end = "refused"
            self._say(start.run_id, "refused", f"{type(exc).__name__}: {exc}", report)
            return report
        try:
            lowlevel = plant.make_lowlevel(params)
            plant.reset()
        except Exception as exc:  # noqa: BLE001 - any failure to start is told, with its words
            plant.close()
            report.end = "refused"
            self._say(start.run_id, "refused", f"{type(exc).__name__}: {exc}", report)
            return report
        self._say(start.run_id, "ready", "", report)
        try:
            report.end = self._follow(plant, lowlevel, params, bool(start.roll), start.run_id, report)
        finally:
            plant.end_run()  # damping for dds.damping_s, whatever ended the run
            plant.close()
        self._say(start.run_id, "ended", json.dumps(report.summary()), report)
        return report

    def _relay_out(self, plant, k: int, period: int, stamp):
        """The robot's newest pose (when it is new) and, at the low level's rate, its LowState_ to
        the link; the pose stamp relayed last."""
        low_out, mocap_out = self._relay
        m = plant._mocap
        if m is not None and m.stamp != stamp:
            mocap_out.write(m)
            stamp = m.stamp
        if k % period == 0 and plant._low is not None:
            low_out.write(plant._low)
        return stamp

    def _follow(self, plant, lowlevel, params, roll: bool, run_id: int, report: RunReport) -> str:
        p, dp = params.plant, params.dds
        decel = abs(params.mpc.bounds.a_x_min)
        period = max(1, round(1.0 / (params.rates.policy_hz * p.dt)))
        g = gd.on_start(run_id, time.monotonic())
        plan, got_at = None, None
        target = lowlevel.update(HOLD, plant)
        t0 = time.perf_counter()
        k = 0
        stamp = None
        brake = None  # the braking low level, made when a plan is late
        while True:
            now_m, now_w = time.monotonic(), time.time()
            msg = self._plans.newest()
            if msg is not None and msg.run_id == run_id and (plan is None or msg.seq != plan.seq):
                new = plan_of(msg)
                if new is None:
                    report.refused_plans += 1
                elif g.mode == gd.RUNNING:  # braking or latched: a plan that comes back moves nothing
                    if got_at is not None:
                        report.plan_gaps_ms.append(1e3 * (now_m - got_at))
                    report.plan_ages_ms.append(1e3 * (now_w - new.stamp))
                    plan, got_at = new, now_m
            for c in self._controls.take(N=16):
                if isinstance(c, Control_):
                    g2 = gd.on_control(g, c.run_id, c.kind, now_m)
                    if g2 is not g:
                        g = g2
                        if g.mode == gd.LATCHED:
                            plant.request_stop()  # damping from this tick on
                            self._say(run_id, "estop", "e-stop from the workstation: damping", report)
                        else:
                            self._say(run_id, "end", "the workstation ended the run: the soft stop", report)
                            return "ended"
            if self._stopping and g.mode != gd.LATCHED:
                g = gd.GuardState(gd.LATCHED, run_id, now_m, reason="onboard stopped")
                plant.request_stop()
                self._say(run_id, "estop", "the on-board process was stopped: damping", report)
            v = float(plant.state[V]) if plant._mocap is not None else 0.0
            age = None if got_at is None else now_m - got_at
            g2 = gd.on_tick(g, now_m, age, v, dp.plan_timeout_s, decel)
            if g2 is not g:
                if g2.mode == gd.BRAKING:
                    self._say(run_id, "plan_timeout", f"no plan for {age if age is not None else now_m - g.since:.3f} s "
                              f"(timeout {dp.plan_timeout_s} s): braking from {g2.v0:.2f} m/s", report)
                elif g2.mode == gd.LATCHED:
                    plant.request_stop()
                    self._say(run_id, "stopped", f"braked to {v:.2f} m/s: damping until a new run starts", report)
                g = g2
            if g.mode == gd.LATCHED and now_m - g.since >= dp.damping_s:
                return g.reason or "latched"
            if k % period == 0 and g.mode in (gd.RUNNING, gd.BRAKING):
                if g.mode == gd.BRAKING:
                    # The brake is the model-based low level's wheel-speed loop on a ramp to zero,
                    # whatever low level drove: a policy trained to track accelerations is no
                    # brake (at a_x = -2 m/s^2 the shipped one sped up from 1.7 to 2.4 m/s).
                    if brake is None:
                        brake = make_lowlevel(with_overrides(params, {"lowlevel": {"kind": "model", "policy": ""}}),
                                              plant.geometry, plant.tau_max)
                    cmd = LowLevelCommand(a_x=-decel, v_target=gd.brake_speed(g, now_m, decel))
                    target = brake.update(cmd, plant)
                elif plan is None:
                    cmd = HOLD
                else:
                    u, z_next = plan.command_at(now_w)
                    if p.targets == "interpolated":
                        z_next = plan.state_at(now_w + p.target_lead_s)
                    cmd = body_command(u, z_next, roll, p.lean_source, params.vehicle.g)
                if g.mode == gd.RUNNING:
                    target = lowlevel.update(cmd, plant)
            try:
                plant.step(target, p.dt)
            except PlantError as exc:
                self._say(run_id, "link_lost", str(exc), report)
                return "link_lost"
            if self._relay is not None:
                stamp = self._relay_out(plant, k, period, stamp)
            k += 1
            report.ticks = k
            wait = t0 + k * p.dt - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
