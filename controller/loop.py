"""The control hierarchy at the paper's rates, on one clock.

One integer tick counter at the plant rate (500 Hz) owns time; everything else fires on
multiples of it: motion capture 100 Hz, MPC 10 Hz, low level and telemetry 50 Hz.

Clocks:
  * "lockstep": simulated time, as fast as the CPU allows. Each MPC request is solved
    before simulated time moves on and acts after the latency, so a run is deterministic
    for a given seed; a solve slower than the deadline counts as a miss and its plan only
    takes effect after the MPC periods its wall-clock solve time overran.
  * "realtime": paced to the wall clock; the solver thread runs free and the 10 Hz
    publisher sends whatever plan is newest (the paper's experimental architecture).

Latency: a plan starts driving the plant `params.plant.latency_s` after the state it was
solved from (communication and low-level delay). Between plans the low level's targets are the
plan's predicted state, interpolated (`params.plant.targets`).

A run ends "completed", "stopped" (the stop event), "rollover", "timeout" (max_time_s of loop
time) or "link_lost" (the plant raised PlantError: a robot that stopped answering). A plant
that is a real robot says so (realtime_only, standing_start) and gets end_run() at the end.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controller.laps import Lap, segment_laps, solve_time_stats, summarize
from controller.lowlevel import body_command
from controller.model import BETA, PSI, PSI_DOT, THETA, THETA_DOT, V, X, Y, theta_star
from controller.mpc import MPC
from controller.mpc_worker import MPCWorker, Plan
from controller.params import CHOICES, Params
from controller.plants.base import PlantError
from controller.reference import RacelineReference

SAMPLE_COLUMNS = (
    "t", "x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta", "a_y", "ltr", "theta_star",
    "progress_m", "cte", "a_x_cmd", "m_psi_cmd", "m_theta_cmd", "lean_target", "solve_ms",
)
TARGET_MODES = CHOICES["plant.targets"]
WHEEL_COLUMNS = ("load_fr", "load_fl", "load_rr", "load_rl")


@dataclass
class RunResult:
    status: str  # completed | stopped | rollover | timeout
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


def _start_state(raceline, roll: bool, params: Params) -> np.ndarray:
    """Flying start on the raceline's first point, at its speed, slip and yaw rate.

    The body starts as the low level would hold it there: leaning at theta* with roll ON,
    level with roll OFF (otherwise the first sample is an artificial LTR spike).
    """
    z = np.zeros(8)
    z[X], z[Y], z[PSI], z[V] = raceline.x[0], raceline.y[0], raceline.psi[0], raceline.v[0]
    z[PSI_DOT] = getattr(raceline, "psi_dot", np.zeros(1))[0]
    z[BETA] = getattr(raceline, "beta", np.zeros(1))[0]
    if roll:
        z[THETA] = float(theta_star(z[V], z[PSI_DOT], params.vehicle))
    return z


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
) -> RunResult:
    """Drive `laps` laps of `track` along `raceline` on `plant`; returns telemetry and metrics.

    Callbacks (called on the loop's thread): on_sample(row) at the telemetry rate, on_lap(lap)
    as each lap completes, on_plan(plan) for each new valid MPC plan (10 Hz).
    """
    if clock not in ("lockstep", "realtime"):
        raise ValueError(f"unknown clock {clock!r} (use lockstep or realtime)")
    if getattr(plant, "realtime_only", False) and clock != "realtime":
        raise ValueError(f"the {plant.name} plant drives a robot on the wall clock: use the realtime clock")
    if params.plant.targets not in TARGET_MODES:
        raise ValueError(f"unknown plant.targets {params.plant.targets!r} (use {' or '.join(TARGET_MODES)})")
    rates, mp = params.rates, params.mpc
    ref = RacelineReference.from_raceline(raceline)
    mpc = mpc or MPC(params, roll=roll)
    mpc.reset()
    lowlevel = plant.make_lowlevel(params)
    rng = np.random.default_rng(seed)
    clk = _Clock(params.plant.dt)
    z0 = _start_state(raceline, roll, params)
    plant.reset(z0)
    if getattr(plant, "standing_start", False):  # a real robot starts where it stands, at rest
        z0 = plant.state.copy()
    max_time_s = max_time_s or 3.0 * laps * raceline.lap_time_s + 10.0

    rec = _Recorder(track, ref, params, on_sample)
    cols = rec.cols
    events: list[dict] = []
    pending: deque[tuple[float, Plan]] = deque()  # plans waiting out the latency
    active: Plan | None = None
    seen_seq = 0
    s_track, _ = track.project(z0[X], z0[Y])
    progress = s_track if s_track < 0.5 * track.length_m else s_track - track.length_m
    s_ref, _ = ref.nearest(z0[X], z0[Y])
    mocap = plant.state
    u_now = np.zeros(3)
    # Until the first plan acts: hold the start state.
    cmd = body_command(u_now, z0, roll, params.plant.lean_source, params.vehicle.g)
    last_solve_ms = 0.0  # telemetry shows 0 until the first solve has finished
    n_laps_done = 0
    was_off = False
    status = "completed"
    wall0 = time.perf_counter()

    worker = MPCWorker(mpc, mp.solver.deadline_s)
    try:
        while True:
            t = clk.t
            if stop is not None and stop.is_set():
                status = "stopped"
                break
            if clock == "realtime":
                ahead = t - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)

            if clk.every(rates.mocap_hz):
                mocap = plant.state
                if params.plant.mocap_noise_std > 0:
                    noise = params.plant.mocap_noise_std * rng.standard_normal(3)
                    mocap[[X, Y, PSI]] += noise

            if clk.every(rates.mpc_hz):
                s_ref, _ = ref.nearest(mocap[X], mocap[Y], s_ref)
                horizon = ref.horizon(s_ref, mp.n, mp.dt)
                seq = worker.submit(t, mocap, horizon, u_now)
                if clock == "lockstep":
                    worker.wait(seq)
            plan = worker.latest()
            if plan is not None and plan.seq > seen_seq:
                seen_seq = plan.seq
                if on_plan is not None:
                    on_plan(plan)
                last_solve_ms = plan.solve_ms
                if clock == "lockstep":
                    # Simulated time: a plan within the deadline acts after the latency alone,
                    # so runs are repeatable; a late plan also waits out the MPC periods its
                    # solve overran.
                    over = plan.solve_ms / 1e3 > mp.solver.deadline_s
                    delay = math.ceil(plan.solve_ms / 1e3 / mp.dt) * mp.dt if over else 0.0
                else:
                    delay = max(0.0, t - plan.t)
                pending.append((plan.t + delay + params.plant.latency_s, plan))
            while pending and pending[0][0] <= t + 1e-9:
                active = pending.popleft()[1]

            if clk.every(rates.policy_hz):
                zs = plant.state
                # 50 Hz: the robot moves <= 6 cm between calls, a 0.25 m window is plenty.
                s_new, offset = track.project(zs[X], zs[Y], progress % track.length_m, window_m=0.25)
                ds = (s_new - progress) % track.length_m
                progress += ds if ds < 0.5 * track.length_m else ds - track.length_m
                off = _off_track(track, s_new, offset)
                if off and not was_off:
                    events.append({"t": t, "kind": "off_track", "detail": f"{offset:+.2f} m from the centerline at s = {s_new:.2f} m"})
                was_off = off
                if active is not None:
                    u_now, z_next = active.command_at(t, mp.dt)
                    if params.plant.targets == "interpolated":
                        z_next = active.state_at(t + params.plant.target_lead_s, mp.dt)
                    cmd = body_command(u_now, z_next, roll, params.plant.lean_source, params.vehicle.g)
                target = lowlevel.update(cmd, plant)
                rec.record(plant, t, progress, cmd, last_solve_ms)
                if progress >= (n_laps_done + 1) * track.length_m:
                    n_laps_done += 1
                    if on_lap is not None:
                        done = segment_laps(np.asarray(cols["t"]), np.asarray(cols["progress_m"]), track.length_m)
                        if done:
                            on_lap(done[-1])
                    if n_laps_done >= laps:
                        break

            try:
                plant.step(target, clk.dt)
            except PlantError as exc:
                events.append({"t": clk.t, "kind": "link_lost", "detail": str(exc)})
                status = "link_lost"
                break
            clk.tick += 1
            for ev in plant.pop_events():
                events.append({"t": ev.t, "kind": ev.kind, "detail": ev.detail})
            if plant.rolled_over:
                status = "rollover"
                break
            if clk.t > max_time_s:
                status = "timeout"
                break
    finally:
        worker.close()
        end = getattr(plant, "end_run", None)
        if end is not None:
            end()

    samples = {c: np.asarray(v, dtype=float) for c, v in cols.items()}
    lap_list = segment_laps(samples["t"], samples["progress_m"], track.length_m)
    summary = summarize(samples, lap_list)
    st = worker.stats
    summary.update(
        mpc_solve_ms=solve_time_stats(st.solve_ms),
        deadline_misses=st.deadline_misses,
        solve_failures=st.failures,
        solves=st.solves,
        rollovers=sum(1 for e in events if e["kind"] == "rollover"),
        lift_offs=sum(1 for e in events if e["kind"] == "lift_off"),
        off_tracks=sum(1 for e in events if e["kind"] == "off_track"),
        completed_laps=len(lap_list),
        status=status,
        sim_time_s=clk.t,
        wall_time_s=time.perf_counter() - wall0,
    )
    return RunResult(status=status, samples=samples, laps=lap_list, summary=summary, events=events,
                     solve_ms=list(st.solve_ms))


def _off_track(track, s: float, offset: float) -> bool:
    """The CG is beyond a track edge (the robot is at least half off the track)."""
    i = int(s / track.ds) % len(track.s)
    return offset > track.w_left[i] or offset < -track.w_right[i]


class _Recorder:
    """Telemetry at the low-level rate; keeps its own raceline hint for the cross-track error."""

    def __init__(self, track, ref: RacelineReference, params: Params, on_sample):
        self.track, self.ref, self.params, self.on_sample = track, ref, params, on_sample
        self.cols: dict[str, list] = {c: [] for c in SAMPLE_COLUMNS}
        self._s_hint: float | None = None

    def record(self, plant, t: float, progress: float, cmd, solve_ms: float) -> None:
        z = plant.state
        tel = plant.telemetry()
        self._s_hint, cte = self.ref.nearest(z[X], z[Y], self._s_hint)
        row = {
            "t": t, "x": z[X], "y": z[Y], "psi": z[PSI], "psi_dot": z[PSI_DOT], "theta": z[THETA],
            "theta_dot": z[THETA_DOT], "v": z[V], "beta": z[BETA], "a_y": tel.a_y, "ltr": tel.ltr,
            "theta_star": float(theta_star(z[V], z[PSI_DOT], self.params.vehicle)), "progress_m": progress,
            "cte": cte, "a_x_cmd": cmd.a_x, "m_psi_cmd": cmd.m_psi, "m_theta_cmd": cmd.m_theta,
            "lean_target": cmd.lean_target, "solve_ms": solve_ms,
        }
        for c in SAMPLE_COLUMNS:
            self.cols[c].append(float(row[c]))
        if tel.wheel_loads is not None:
            for c, val in zip(WHEEL_COLUMNS, tel.wheel_loads):
                row[c] = float(val)
                self.cols.setdefault(c, []).append(float(val))
        if self.on_sample is not None:
            self.on_sample(row)
