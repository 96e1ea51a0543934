"""One run in its own OS process: `run_process(spec, conn, stop_event, estop_event)`.

The process builds the plant and the MPC from a `RunSpec` (plain data, picklable), drives
`controller.loop.RunLoop` exactly as `run_laps` does (lockstep runs give the samples they
give in-process), and sends messages over `conn` (one end of a pipe; the supervisor reads the
other), in this order:

    {"type": "driving"}                               plant and MPC built; connect, stand-up, drive
    {"type": "stage", "stage": {...}}                 the out-lap or lap k of n and its share driven
                                                      (controller.run_process.stage; a few a second)
    {"type": "samples", "lap": n, "rows": [...]}      live view: every `sample_every`-th sample,
                                                      batched (<= sample_batch rows, <= 20 ms)
    {"type": "plan", "t", "x", "y"}                   live view: the MPC's predicted path (10 Hz)
    {"type": "lap", "lap": row, "samples": cols}      a completed lap, its row and all its samples
    {"type": "tail", "lap": n, "samples": cols}       samples after the last lap (no lap row)
    {"type": "result", "status", "summary", "events", "n_events", "n_laps", "live_dropped"}
  | {"type": "error", "error": one line, "traceback"} the run could not be built or driven

The control loop never blocks on the pipe: callbacks put messages in an `Outbox` that a
sender thread writes out. The outbox is bounded for live-view messages (samples, plans: past
`max_live_pending` waiting, new ones are dropped and counted) and unbounded for laps, tails
and the result, which are never dropped.

Stopping: `stop_event` (and `estop_event`, which the supervisor sets with it) is watched by a
thread that sets the loop's own stop Event; SIGTERM does the same, SIGINT is ignored (the
supervisor decides), and so does losing the supervisor (the pipe breaks, or the parent
process is gone). The loop checks the Event every plant tick; the plant gets `end_run()`
(the robot: damping for dds.damping_s) at every end, also when connecting or standing up
fails, and a stop that comes before the plant was touched ends the run without touching it.
A plant with `bind_stop` (the DDS robot plant) gets the loop's stop Event before its reset, so
connecting and standing up honour the stop (it damps and raises; a failure raised because of
the stop ends the run `stopped`, not failed).
"""

from __future__ import annotations

import importlib
import os
import signal
import threading
import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Any

from controller.jsonsafe import clean
from controller.loop import RunLoop
from controller.params import Params, with_overrides
from controller.raceline.files import raceline_from_dict
from controller.registry import make_plant
from controller.run_process.book import LapBuffer
from controller.run_process.stage import StageReporter
from controller.track.geometry import track_from_dict

MESSAGE_TYPES = ("driving", "stage", "samples", "plan", "lap", "tail", "result", "error")
LIVE_TYPES = ("samples", "plan")


@dataclass(frozen=True)
class RunSpec:
    """A run as plain data: what `run_process` needs, nothing of the server."""

    run_id: int
    track: dict[str, Any]  # the track description (segments or points), as stored
    track_name: str
    raceline: dict[str, Any]  # controller.raceline.files.raceline_to_dict
    params: dict[str, Any]  # controller.params.to_dict (applied on top of Params())
    plant: str = "bicycle"
    roll: bool = True
    laps: int = 1
    clock: str = "lockstep"
    seed: int = 0
    robot_model: str | None = None
    roll_model: str | None = None
    max_time_s: float | None = None
    sample_every: int = 1  # live view: every n-th sample (the stored telemetry has all)
    sample_batch: int = 25  # live view: samples per message at most
    max_live_pending: int = 256  # live-view messages waiting in the outbox before new ones drop
    mpc_factory: str | None = None  # "module:callable(params, roll=...)" instead of controller.mpc.MPC
    # "realtime": a wall-clock run's process asks the OS for real-time scheduling (SCHED_FIFO)
    # so HTTP handlers, the 3D view and load generators on the same cores wait for the robot's
    # loop, not the other way round; "normal": the default time sharing. Lockstep runs always
    # share: they compute as fast as they can and would starve the machine at FIFO priority.
    priority: str = "realtime"
    # The dead-man of a wall-clock run: a supervisor that has not read from the run for this
    # long [s] is gone or hung, and the run brings the robot to the soft stop by itself (the
    # supervisor's reads are its heartbeat, `beat` of run_process). 0: off. Lockstep runs
    # drive no robot and have none.
    deadman_s: float = 5.0
    # Publish the run on ROS 2 beside it (controller.link.ros2_bridge): on ROS_DOMAIN_ID, on
    # the robot link's interface (params.dds.interface); its counts go in the summary ("ros2").
    ros2: bool = False
    extra: dict[str, Any] = field(default_factory=dict)


class Outbox:
    """Messages from the loop's thread to the pipe, through a sender thread; never blocks."""

    def __init__(self, conn, max_live: int = 256, on_broken=None):
        self.conn, self.max_live, self.on_broken = conn, max(1, int(max_live)), on_broken
        self.dropped = 0  # live-view messages dropped because the supervisor was not reading
        self.sent = 0
        self.broken = False
        self._q: deque[tuple[dict, bool]] = deque()
        self._live = 0
        self._cond = threading.Condition()
        self._closed = False
        self._thread = threading.Thread(target=self._send_loop, name="run-outbox", daemon=True)

    def start(self) -> "Outbox":
        self._thread.start()
        return self

    def put(self, msg: dict, live: bool = False) -> bool:
        """Queue a message; a live-view one is dropped (False) when max_live are waiting."""
        with self._cond:
            if self.broken:
                return False
            if live:
                if self._live >= self.max_live:
                    self.dropped += 1
                    return False
                self._live += 1
            self._q.append((msg, live))
            self._cond.notify()
        return True

    def _send_loop(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._q or self._closed)
                if not self._q:
                    return
                msg, live = self._q.popleft()
                if live:
                    self._live -= 1
            try:
                self.conn.send(msg)
                self.sent += 1
            except (OSError, EOFError, ValueError):  # the supervisor is gone: stop the run
                with self._cond:
                    self.broken = True
                    self._q.clear()
                if self.on_broken is not None:
                    self.on_broken()
                return

    def close(self, timeout: float | None = 30.0) -> None:
        """Send what is queued, then end the sender thread."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _make_mpc(spec: RunSpec, params: Params):
    if spec.mpc_factory:
        module, _, name = spec.mpc_factory.partition(":")
        factory = getattr(importlib.import_module(module), name)
        return factory(params, roll=spec.roll)
    from controller.mpc.solver import MPC

    return MPC(params, roll=spec.roll)


def _end_run(plant) -> None:
    end = getattr(plant, "end_run", None)
    if end is not None:
        end()


def _stopped_early(outbox: Outbox, detail: str | None = None) -> dict:
    events = [{"t": 0.0, "kind": "stopped", "detail": detail}] if detail else []
    return {"type": "result", "status": "stopped", "summary": {"status": "stopped", "completed_laps": 0,
                                                               "sim_time_s": 0.0},
            "events": events, "n_events": len(events), "n_laps": 0, "live_dropped": outbox.dropped}


def drive(spec: RunSpec, outbox: Outbox, stop: threading.Event) -> dict:
    """Build and drive the run; the result message (laps and samples went out on the way)."""
    params = with_overrides(Params(), spec.params)
    track = track_from_dict(spec.track, name=spec.track_name)
    raceline = raceline_from_dict(spec.raceline, where=f"raceline of run {spec.run_id}")
    plant = make_plant(spec.plant, params, seed=spec.seed, roll_model=spec.roll_model, robot_model=spec.robot_model)
    mpc = _make_mpc(spec, params)
    if stop.is_set():  # stopped before the plant was touched: nothing to drive, nothing to damp
        return _stopped_early(outbox)
    # The robot (controller.link) honours the stop while connecting and standing up: it damps
    # and raises LinkStopped (a PlantError), as it damps on any other failure inside reset.
    own_reset_damping = hasattr(plant, "bind_stop")  # RunLoop binds the stop to it

    buf = LapBuffer(params.laps.out_laps)
    every, batch_max = max(1, int(spec.sample_every)), max(1, int(spec.sample_batch))
    batch: list[dict] = []
    batch_t0 = [0.0]

    def flush() -> None:
        if batch:
            outbox.put({"type": "samples", "lap": buf.current_lap, "rows": list(batch)}, live=True)
            batch.clear()

    timing: dict = {}

    def on_timing(tm: dict) -> None:  # called just before on_sample, for the same sample
        timing.update(lateness_ms=tm["lateness_ms"], plan_age_ms=tm["plan_age_ms"],
                      deadline_misses=tm["deadline_misses"])

    stages = StageReporter(lambda st: outbox.put({"type": "stage", "stage": st}), track.length_m,
                           params.laps.out_laps, spec.laps)

    def on_sample(row: dict) -> None:
        buf.on_sample(row)  # stored: exactly the telemetry columns
        stages.on_sample(row["progress_m"])
        if (buf.count - 1) % every == 0:
            if not batch:
                batch_t0[0] = time.perf_counter()
            batch.append(clean({**row, **timing}))  # live only: the loop's timing rides along
            if len(batch) >= batch_max or time.perf_counter() - batch_t0[0] >= 0.02:
                flush()

    def on_lap(lap) -> None:
        flush()
        row, cols = buf.on_lap(lap)
        outbox.put({"type": "lap", "lap": row, "samples": cols})

    def on_plan(plan) -> None:
        outbox.put({"type": "plan", "t": plan.t, "x": clean(plan.Z[:, 0]), "y": clean(plan.Z[:, 1])}, live=True)

    bridge = _ros2_bridge(spec, params)
    if bridge is not None:  # after the live view's callbacks: its writes never wait on DDS anyway
        on_sample, on_plan = _both(on_sample, bridge.on_sample), _both(on_plan, bridge.on_plan)
    outbox.put({"type": "driving"})
    stages.start()
    # The protected region starts before connecting and standing up (RunLoop.__init__ resets
    # the plant): whatever fails there, the plant gets end_run (RunLoop.run has it from then on).
    try:
        loop = RunLoop(track, raceline, plant, params, roll=spec.roll, laps=spec.laps, clock=spec.clock,
                       seed=spec.seed, mpc=mpc, stop=stop, on_sample=on_sample, on_lap=on_lap, on_plan=on_plan,
                       max_time_s=spec.max_time_s, on_timing=on_timing)
    except BaseException as exc:
        if not own_reset_damping:
            _end_run(plant)
        if bridge is not None:
            bridge.close()
        if stop.is_set() and isinstance(exc, Exception):  # cut short by the stop: a stopped run
            return _stopped_early(outbox, f"stopped while connecting or standing up: {_one_line(exc)}")
        raise
    try:
        result = loop.run()
    finally:  # the plant has had end_run: what is still queued for ROS 2 may go out now
        ros2 = bridge.close() if bridge is not None else None
    flush()
    tail = buf.take_remaining()
    if tail:
        outbox.put({"type": "tail", "lap": buf.current_lap, "samples": tail})
    summary = {**result.summary, "scheduling": spec.extra.get("scheduling", "normal")}
    if ros2 is not None:
        summary["ros2"] = ros2
    return {"type": "result", "status": result.status, "summary": clean(summary),
            "events": clean(result.events[:200]), "n_events": len(result.events), "n_laps": len(result.laps),
            "live_dropped": outbox.dropped}


def _both(first, then):
    def call(arg) -> None:
        first(arg)
        then(arg)

    return call


def _ros2_bridge(spec: RunSpec, params: Params):
    """The run's ROS 2 publisher, or None when the spec does not ask for one (no DDS loaded)."""
    if not spec.ros2:
        return None
    from controller.link.ros2_bridge import Ros2Bridge

    return Ros2Bridge(params.mpc.dt, interface=params.dds.interface)


WATCH_S = 0.005  # how often a run process looks at its stop events and its supervisor


def run_process(spec: RunSpec, conn, stop_event, estop_event=None, beat=None) -> None:
    """The run process's entry (multiprocessing target): drive the run, send the messages.
    `beat` (a shared double, time.monotonic() of the supervisor's last read) arms the dead-man
    of a wall-clock run (RunSpec.deadman_s)."""
    stop = threading.Event()
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C in a terminal: the supervisor decides
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    except ValueError:  # not the main thread (run in-process, e.g. a test)
        pass
    outbox = Outbox(conn, spec.max_live_pending, on_broken=stop.set).start()
    parent = os.getppid()
    finished = threading.Event()
    deadman = beat is not None and spec.deadman_s > 0 and spec.clock == "realtime"
    stopped_by: list[str] = []

    def watch() -> None:
        # Polled, never waited on: a process waiting on a multiprocessing Event makes the
        # setter's set() block until this thread has woken (its Condition waits for the
        # sleeper's acknowledgement), and the setter is the server's e-stop on its event loop.
        while not finished.wait(WATCH_S):
            if stop_event.is_set() or (estop_event is not None and estop_event.is_set()):
                stop.set()
                return
            if os.getppid() != parent:  # the supervisor died: stop (the robot gets damping)
                stopped_by.append("the supervisor died (dead-man)")
                stop.set()
                return
            silent = time.monotonic() - beat.value if deadman else 0.0
            if silent > spec.deadman_s:  # alive but not reading: hung, or starved
                stopped_by.append(f"the supervisor was silent for {silent:.1f} s (dead-man, {spec.deadman_s:g} s)")
                stop.set()
                return

    threading.Thread(target=watch, name="run-stop-watch", daemon=True).start()
    try:
        msg = drive(spec, outbox, stop)
    except BaseException as exc:  # noqa: BLE001 - every failure is reported, with its reason
        msg = {"type": "error", "error": _one_line(exc), "traceback": traceback.format_exc()}
    finally:
        finished.set()
    if stopped_by and msg.get("type") == "result":
        msg["stopped_by"] = stopped_by[0]
    outbox.put(msg)
    outbox.close()
    try:
        conn.close()
    except OSError:
        pass


RT_PRIORITY = 20  # SCHED_FIFO 1-99: above every time-shared thread, below the kernel's own
RT_NICE = -10  # the fallback where FIFO is not allowed but a higher nice is


def raise_priority(spec: RunSpec) -> str:
    """Best effort, for this process and every thread it starts later (threads inherit the
    policy): what it got, in words. Never raises: a run without privileges still runs."""
    if spec.priority != "realtime" or spec.clock != "realtime":
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(RT_PRIORITY))
        return f"SCHED_FIFO {RT_PRIORITY}"
    except (AttributeError, PermissionError, OSError):
        return raise_nice()


def raise_nice() -> str:
    """A higher nice level (RT_NICE) for this process, best effort: what it got, in words."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, RT_NICE)
        return f"nice {RT_NICE}"
    except (AttributeError, PermissionError, OSError):
        return "normal (no privilege for more)"


def process_main(spec: RunSpec, conn, stop_event, estop_event=None, beat=None) -> None:
    """`run_process` as a process's whole life: once everything is sent, exit at once (no
    interpreter teardown of numpy, CasADi, MuJoCo: the supervisor sees the end sooner)."""
    code = 0
    spec.extra["scheduling"] = raise_priority(spec)
    try:
        run_process(spec, conn, stop_event, estop_event, beat)
    except BaseException:  # noqa: BLE001
        traceback.print_exc()
        code = 1
    finally:
        try:
            import sys

            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
