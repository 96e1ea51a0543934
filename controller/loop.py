"""The control hierarchy at the paper's rates, on one clock.

One integer tick counter at the plant rate (500 Hz) owns time; everything else fires on
multiples of it: motion capture 100 Hz, MPC 10 Hz, low level and telemetry 50 Hz. `RunLoop`
holds a run's state between ticks; its `tick` reads like the phases: sense (motion capture),
plan (the MPC request), publish (the newest plan, after the latency), act (the low level),
record (telemetry, laps), step_plant.

Clocks:
  * "lockstep": simulated time, as fast as the CPU allows. Each MPC request is solved
    before simulated time moves on and acts after the latency, whatever its wall-clock solve
    took, so a run is deterministic for a given seed on any machine under any load. A solve
    slower than the deadline is still counted as a miss and its time reported; a plan that
    waits for its solve in simulated time is a parameter (`params.plant.solve_time_model`:
    "measured" is the wall-clock rule, machine-dependent; "fixed" a deliberate solve time).
  * "realtime": paced to the wall clock; the solver thread runs free and the 10 Hz
    publisher sends whatever plan is newest (the paper's experimental architecture).

Timing: realtime runs record each plant tick's lateness (wall clock minus the tick's scheduled
time, after pacing); both clocks record at each telemetry sample the age of the plan that
drives (t minus the time of the state it was solved from). The summary's `timing` has their
p50/p99/max and the deadline misses; `on_timing` gets them per sample, apart from the stored
telemetry row (the store has fixed sample columns).

Latency: a plan starts driving the plant `params.plant.latency_s` after the state it was
solved from (communication and low-level delay). Between plans the low level's targets are the
plan's predicted state, interpolated (`params.plant.targets`).

A run ends "completed", "stopped" (the stop event), "rollover", "timeout" (max_time_s of loop
time), "link_lost" (the plant raised PlantError: a robot that stopped answering) or "failed"
(the MPC thread crashed; the reason is the "solver_crashed" event's detail). A plant that is a
real robot says so (realtime_only, standing_start) and gets end_run() at every end (on the
robot: damping).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np

from controller.laps import Lap, segment_laps, solve_time_stats, summarize
from controller.lowlevel.command import body_command
from controller.model import BETA, PSI, PSI_DOT, THETA, V, X, Y, discrete_step, theta_star
from controller.mpc.reference import RacelineReference
from controller.mpc.solver import MPC
from controller.mpc.worker import MPCWorker, Plan, SolverCrashed
from controller.params import Params
from controller.plants.base import PlantError
from controller.recording import Recorder, Timing

CLOCKS = ("lockstep", "realtime")


@dataclass
class RunResult:
    status: str  # completed | stopped | rollover | timeout | link_lost | failed
    samples: dict[str, np.ndarray]
    laps: list[Lap]
    summary: dict
    events: list[dict] = field(default_factory=list)
    solve_ms: list[float] = field(default_factory=list)  # every MPC solve's wall time

    def lap_rows(self) -> list[dict]:
        return [{"lap": lp.lap, "time_s": lp.time_s, "t_start": lp.t_start, "t_end": lp.t_end} for lp in self.laps]


@dataclass
class _Clock:
    dt: float
    tick: int = 0

    @property
    def t(self) -> float:
        return self.tick * self.dt

    def every(self, hz: float) -> bool:
        period = max(1, round(1.0 / (hz * self.dt)))
        return self.tick % period == 0


STARTS = ("flying", "standing")


def _start_state(raceline, roll: bool, params: Params, start: str = "flying") -> np.ndarray:
    """On the raceline's first point, heading along it. Flying: at the raceline's speed, slip
    and yaw rate, the body as the low level would hold it there (leaning at theta* with roll ON,
    level with roll OFF; otherwise the first sample is an artificial LTR spike). Standing: at
    rest and level."""
    if start not in STARTS:
        raise ValueError(f"start must be one of {', '.join(STARTS)}, got {start!r}")
    z = np.zeros(8)
    z[X], z[Y], z[PSI] = raceline.x[0], raceline.y[0], raceline.psi[0]
    if start == "standing":
        return z
    z[V] = raceline.v[0]
    z[PSI_DOT] = getattr(raceline, "psi_dot", np.zeros(1))[0]
    z[BETA] = getattr(raceline, "beta", np.zeros(1))[0]
    if roll:
        z[THETA] = float(theta_star(z[V], z[PSI_DOT], params.vehicle))
    return z


def _off_track(track, s: float, offset: float) -> bool:
    """The CG is beyond a track edge (the robot is at least half off the track)."""
    i = int(s / track.ds) % len(track.s)
    return offset > track.w_left[i] or offset < -track.w_right[i]


class RunLoop:
    """One run of `laps` laps: `run()` ticks until an end status; see `run_laps` for the arguments."""

    def __init__(self, track, raceline, plant, params: Params = Params(), roll: bool = True, laps: int = 10,
                 clock: str = "lockstep", seed: int = 0, mpc: MPC | None = None,
                 stop: threading.Event | None = None, on_sample: Callable[[dict], None] | None = None,
                 on_lap: Callable[[Lap], None] | None = None, on_plan: Callable[[Plan], None] | None = None,
                 max_time_s: float | None = None, on_timing: Callable[[dict], None] | None = None,
                 start: str | None = None):
        if clock not in CLOCKS:
            raise ValueError(f"unknown clock {clock!r} (use lockstep or realtime)")
        if getattr(plant, "realtime_only", False) and clock != "realtime":
            raise ValueError(f"the {plant.name} plant drives a robot on the wall clock: use the realtime clock")
        self.track, self.plant, self.params, self.roll, self.laps = track, plant, params, roll, laps
        self.realtime = clock == "realtime"
        self.stop, self.on_lap, self.on_plan, self.on_timing = stop, on_lap, on_plan, on_timing
        self.ref = RacelineReference.from_raceline(raceline)
        self.mpc = mpc or MPC(params, roll=roll)
        self.mpc.reset()
        self.lowlevel = plant.make_lowlevel(params)
        self.rng = np.random.default_rng(seed)
        self.clock = _Clock(params.plant.dt)
        self.start = start or params.laps.start
        self.out_laps = params.laps.out_laps  # untimed laps before the `laps` timed ones
        z0 = _start_state(raceline, roll, params, self.start)
        if stop is not None and hasattr(plant, "bind_stop"):
            plant.bind_stop(stop)  # the robot's connect and stand-up honour a stop too
        if hasattr(plant, "configure"):  # the on-board robot drives the low level: it needs the switch
            plant.configure(roll=roll)
        plant.reset(z0)
        if getattr(plant, "standing_start", False):  # a real robot starts where it stands, at rest
            z0 = plant.state.copy()
            self.start = "standing"
        self.max_time_s = max_time_s or 3.0 * (laps + self.out_laps) * raceline.lap_time_s + 10.0
        self.recorder = Recorder(track, self.ref, params, on_sample)
        self.timing = Timing()
        self.events: list[dict] = []
        self.pending: deque[tuple[float, Plan]] = deque()  # plans waiting out the latency
        self.active: Plan | None = None
        self.newest: Plan | None = None  # the last plan solved, before it waits out the latency
        self.seen_seq = 0
        s_track, _ = track.project(z0[X], z0[Y])
        self.progress = s_track if s_track < 0.5 * track.length_m else s_track - track.length_m
        self.s_ref, _ = self.ref.nearest(z0[X], z0[Y])
        self.mocap = plant.state
        self.u_now = np.zeros(3)
        # Until the first plan acts: hold the start state.
        self.cmd = body_command(self.u_now, z0, roll, params.plant.lean_source, params.vehicle.g)
        self.target = None
        self.last_solve_ms = 0.0  # telemetry shows 0 until the first solve has finished
        self.laps_done = 0
        self.was_off = False
        self.worker: MPCWorker | None = None
        self.wall0 = time.perf_counter()

    def run(self) -> RunResult:
        if self.realtime:
            self.prime()
        self.wall0 = time.perf_counter()
        self.epoch0 = time.time()  # the run's t = 0 on the wall clock: the on-board robot's plan times
        self.worker = MPCWorker(self.mpc, self.params.mpc.solver.deadline_s)
        status = None
        try:
            while status is None:
                status = self.tick()
        except SolverCrashed as exc:  # the last plan must not drive on: end now, the robot gets damping
            self.events.append({"t": self.clock.t, "kind": "solver_crashed", "detail": str(exc)})
            status = "failed"
        finally:
            # Damping first, then join the MPC thread (which may be mid-solve).
            end = getattr(self.plant, "end_run", None)
            try:
                if end is not None:
                    end()
            finally:
                self.worker.close()
        return self.result(status)

    def prime(self) -> None:
        """Realtime only: one solve from the start state before the clock starts. A cold solve
        runs 4x the SQP iterations of a warm one; on the wall clock it would be the run's slowest
        solve and its plan the latest. Lockstep skips it, so its runs stay as they were."""
        mp = self.params.mpc
        self.mpc.solve(self.mocap, self.ref.horizon(self.s_ref, mp.n, mp.dt), self.u_now)

    def tick(self) -> str | None:
        """One plant tick (2 ms); the run's end status, or None to go on."""
        clk, rates = self.clock, self.params.rates
        t = clk.t
        if self.stop is not None and self.stop.is_set():
            return "stopped"
        if self.realtime:
            self.pace(t)
        if clk.every(rates.mocap_hz):
            self.sense()
        if clk.every(rates.mpc_hz):
            self.plan(t)
        self.publish(t)
        if clk.every(rates.policy_hz):
            self.follow_progress(t)
            self.act(t)
            if self.record(t):
                return "completed"
        return self.step_plant()

    def pace(self, t: float) -> None:
        """Wait for tick time t on the wall clock; how late the tick starts goes to the timing."""
        now = time.perf_counter() - self.wall0
        if t > now:
            time.sleep(t - now)
            now = time.perf_counter() - self.wall0
        self.timing.tick(now - t)

    def sense(self) -> None:
        """Motion capture: the plant's pose, with the noise of params.plant.mocap_noise_std."""
        self.mocap = self.plant.state
        std = self.params.plant.mocap_noise_std
        if std > 0:
            self.mocap[[X, Y, PSI]] += std * self.rng.standard_normal(3)

    def plan(self, t: float) -> None:
        """Ask the MPC for a plan from the newest mocap state (lockstep: and wait for it); with
        mpc.predict_s, from that state predicted ahead under the command now driving."""
        mp = self.params.mpc
        z0, t0 = self.mocap, t
        if mp.predict_s > 0:
            z0 = np.asarray(discrete_step(self.mocap, self.u_now, self.params.vehicle, mp.predict_s, mp.scheme), float)
            t0 = t + mp.predict_s
        self.s_ref, _ = self.ref.nearest(z0[X], z0[Y], self.s_ref)
        horizon = self.ref.horizon(self.s_ref, mp.n, mp.dt)
        seq = self.worker.submit(t0, z0, horizon, self.u_now)
        if not self.realtime:
            self.worker.wait(seq)

    def publish(self, t: float) -> None:
        """Queue a new plan behind the latency; the newest plan whose time has come drives."""
        plan = self.worker.latest()
        if plan is not None and plan.seq > self.seen_seq:
            self.seen_seq, self.newest = plan.seq, plan
            if self.on_plan is not None:
                self.on_plan(plan)
            if hasattr(self.plant, "send_plan"):  # the on-board robot: the plan goes out now, the
                self.plant.send_plan(plan, self.epoch0)  # network is the latency
            self.last_solve_ms = plan.solve_ms
            # plan.t is its start state's time: predict_s after the measurement it came from
            asked = plan.t - self.params.mpc.predict_s
            delay = max(0.0, t - asked) if self.realtime else self.solve_delay(plan)
            self.pending.append((asked + delay + self.params.plant.latency_s, plan))
        while self.pending and self.pending[0][0] <= t + 1e-9:
            self.active = self.pending.popleft()[1]

    def solve_delay(self, plan: Plan) -> float:
        """Lockstep: the simulated time a plan waits for its solve, before the latency.

        "none" (the default) never waits, so the machine's load cannot reach the samples; the
        other models wait out the MPC periods a solve slower than the deadline overran.
        """
        p, mp = self.params.plant, self.params.mpc
        if p.solve_time_model == "none":
            return 0.0
        solve_s = plan.solve_ms / 1e3 if p.solve_time_model == "measured" else p.solve_time_s
        return math.ceil(solve_s / mp.dt) * mp.dt if solve_s > mp.solver.deadline_s else 0.0

    def follow_progress(self, t: float) -> None:
        """Arc length driven since the start (laps included), and off-track events on the way."""
        track, zs = self.track, self.plant.state
        # 50 Hz: the robot moves <= 6 cm between calls, a 0.25 m window is plenty.
        s_new, offset = track.project(zs[X], zs[Y], self.progress % track.length_m, window_m=0.25)
        ds = (s_new - self.progress) % track.length_m
        self.progress += ds if ds < 0.5 * track.length_m else ds - track.length_m
        off = _off_track(track, s_new, offset)
        if off and not self.was_off:
            self.events.append({"t": t, "kind": "off_track",
                                "detail": f"{offset:+.2f} m from the centerline at s = {s_new:.2f} m"})
        self.was_off = off

    def act(self, t: float) -> None:
        """The active plan's command for now, through the low level: the plant's next target."""
        p, mp = self.params.plant, self.params.mpc
        if self.active is not None:
            self.u_now, z_next = self.active.command_at(t, mp.dt)
            if p.targets == "interpolated":
                z_next = self.active.state_at(t + p.target_lead_s, mp.dt)
            self.cmd = body_command(self.u_now, z_next, self.roll, p.lean_source, self.params.vehicle.g)
        self.target = self.lowlevel.update(self.cmd, self.plant)

    def record(self, t: float) -> bool:
        """One telemetry sample (on_timing, then on_sample); on_lap for a lap just completed.
        True once the last lap is done."""
        age_ms = 1e3 * (t - self.active.t) if self.active is not None else math.nan
        late_ms = self.timing.sample(age_ms)
        if self.on_timing is not None:
            misses = self.worker.stats.deadline_misses if self.worker is not None else 0
            self.on_timing({"t": t, "lateness_ms": None if math.isnan(late_ms) else late_ms,
                            "plan_age_ms": None if math.isnan(age_ms) else age_ms, "deadline_misses": misses})
        issued = self.newest.U[0] if self.newest is not None else self.u_now  # as sent: its first input, held
        self.recorder.record(self.plant, t, self.progress, self.cmd, self.last_solve_ms, issued)
        if self.progress < (self.laps_done + 1) * self.track.length_m:
            return False
        self.laps_done += 1  # laps driven, the out-lap included
        if self.on_lap is not None:
            cols = self.recorder.cols
            done = segment_laps(np.asarray(cols["t"]), np.asarray(cols["progress_m"]), self.track.length_m)
            if done:
                last = done[-1]
                timed = last.lap - self.out_laps
                # the out-lap goes out as lap 0: its samples are kept (stored as outside the laps)
                self.on_lap(replace(last, lap=max(timed, 0)))
        return self.laps_done >= self.laps + self.out_laps

    def step_plant(self) -> str | None:
        """Advance the plant one tick; the end status it caused (link lost, rollover, timeout)."""
        clk = self.clock
        try:
            self.plant.step(self.target, clk.dt)
        except PlantError as exc:
            self.events.append({"t": clk.t, "kind": "link_lost", "detail": str(exc)})
            return "link_lost"
        clk.tick += 1
        for ev in self.plant.pop_events():
            self.events.append({"t": ev.t, "kind": ev.kind, "detail": ev.detail})
        if self.plant.rolled_over:
            return "rollover"
        if clk.t > self.max_time_s:
            return "timeout"
        return None

    def result(self, status: str) -> RunResult:
        samples = {c: np.asarray(v, dtype=float) for c, v in self.recorder.cols.items()}
        lap_list = segment_laps(samples["t"], samples["progress_m"], self.track.length_m, self.out_laps)
        summary = summarize(samples, lap_list)
        st, events = self.worker.stats, self.events
        summary.update(
            mpc_solve_ms=solve_time_stats(st.solve_ms),
            deadline_misses=st.deadline_misses,
            solve_failures=st.failures,
            solves=st.solves,
            rollovers=sum(1 for e in events if e["kind"] == "rollover"),
            lift_offs=sum(1 for e in events if e["kind"] == "lift_off"),
            off_tracks=sum(1 for e in events if e["kind"] == "off_track"),
            completed_laps=len(lap_list),
            start=self.start,
            out_laps=self.out_laps,
            status=status,
            sim_time_s=self.clock.t,
            wall_time_s=time.perf_counter() - self.wall0,
            timing=self.timing.summary(st.deadline_misses),
        )
        return RunResult(status=status, samples=samples, laps=lap_list, summary=summary, events=events,
                         solve_ms=list(st.solve_ms))


def run_laps(
    track,
    raceline,
    plant,
    params: Params = Params(),
    roll: bool = True,
    laps: int = 10,
    clock: str = "lockstep",
    seed: int = 0,
    mpc: MPC | None = None,
    stop: threading.Event | None = None,
    on_sample: Callable[[dict], None] | None = None,
    on_lap: Callable[[Lap], None] | None = None,
    on_plan: Callable[[Plan], None] | None = None,
    max_time_s: float | None = None,
    on_timing: Callable[[dict], None] | None = None,
    start: str | None = None,
) -> RunResult:
    """Drive `laps` laps of `track` along `raceline` on `plant`; returns telemetry and metrics.

    Callbacks (called on the loop's thread): on_sample(row) at the telemetry rate, on_lap(lap)
    as each lap completes, on_plan(plan) for each new valid MPC plan (10 Hz), on_timing(timing)
    just before each on_sample: {"t", "lateness_ms" (realtime: the worst tick since the last
    sample; None in lockstep), "plan_age_ms" (None before the first plan acts), "deadline_misses"
    (so far)}. Timing is not a telemetry column: a consumer shows it live, the store never sees it.
    """
    return RunLoop(track, raceline, plant, params, roll=roll, laps=laps, clock=clock, seed=seed, mpc=mpc,
                   stop=stop, on_sample=on_sample, on_lap=on_lap, on_plan=on_plan, max_time_s=max_time_s,
                   on_timing=on_timing, start=start).run()
