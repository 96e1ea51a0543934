"""The run manager: owns the controller loops of the server's runs.

A run goes queued -> running -> completed | stopped | aborted | failed, and the store always
has its current status. `max_concurrent_runs` worker threads take queued runs in order;
each prepares the run (track, raceline from the store or optimized and saved, plant, MPC)
and drives `controller.loop.run_laps`. Every lap is committed with its samples (one store
transaction) the moment it completes, so a crash loses at most the lap in progress, and a
run's terminal status is written only after all its laps.

Stopping: `stop`/`estop` set the run's stop event, which `run_laps` checks every plant tick
(2 ms simulated); a queued run, or one still preparing, is marked stopped at once. Ends of
`run_laps` map to run statuses: completed -> completed, stopped -> stopped, rollover and
timeout -> aborted (with the reason as the error text).

Live telemetry goes to `self.live` (a `LiveHub`): {"type": "status" | "sample" | "lap" |
"final", "run_id", ...}.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import queue
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any

from controller.laps import Lap, lap_table
from controller.loop import run_laps
from controller.mpc import MPC
from controller.params import Params, ParamsError, to_dict, with_overrides
from controller.plants import PLANTS, REALTIME_ONLY, make_plant
from controller.runfile import code_version

from server.services.errors import InvalidInput, NotFound, ServiceError
from server.services.live import LiveHub
from server.services.racelines import Racelines

log = logging.getLogger(__name__)

MAX_LAPS = 100
TERMINAL = ("completed", "stopped", "aborted", "failed")
RESULT_STATUS = {"completed": "completed", "stopped": "stopped", "rollover": "aborted", "timeout": "aborted",
                 "link_lost": "aborted"}


def clean(x: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy scalars and arrays -> Python numbers and lists."""
    if isinstance(x, dict):
        return {str(k): clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean(v) for v in x]
    if hasattr(x, "tolist"):  # numpy array or scalar
        return clean(x.tolist())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    return x


@dataclass(frozen=True)
class RunRequest:
    """A validated start request."""

    track_id: int
    plant: str
    roll: bool
    laps: int
    seed: int
    params: Params
    realtime: bool
    robot_model: str | None
    roll_model: str | None


@dataclass
class _Active:
    """A run this process owns (queued or running); dropped once its status is terminal."""

    run_id: int
    req: RunRequest
    stop: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    phase: str = "queued"  # queued | preparing | driving
    final: bool = False
    laps_done: int = 0
    sim_time_s: float = 0.0
    reason: str = "stopped by the operator"


def _bool(value: Any, name: str) -> bool:
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.strip().lower() in ("on", "true", "1", "yes", "off", "false", "0", "no"):
        return value.strip().lower() in ("on", "true", "1", "yes")
    raise InvalidInput(f"{name} must be true or false (or 'on'/'off'), got {value!r}")


def _int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise InvalidInput(f"{name} must be an integer, got {value!r}")
    return value


class RunManager:
    def __init__(self, store, settings=None, live: LiveHub | None = None, racelines: Racelines | None = None,
                 sample_every: int = 1):
        """`settings`: anything with `max_concurrent_runs` (default 2) and `data_dir`.

        sample_every: publish every n-th telemetry sample live (1: all, 50 Hz simulated).
        """
        self.store = store
        self.max_concurrent_runs = max(1, int(getattr(settings, "max_concurrent_runs", 2) or 1))
        self.data_dir = getattr(settings, "data_dir", "data")
        self.live = live or LiveHub()
        self.racelines = racelines or Racelines(store)
        self.sample_every = max(1, int(sample_every))
        self.code_version = code_version()
        self._lock = threading.RLock()
        self._active: dict[int, _Active] = {}
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._closed = False
        # Runs a dead process left queued or running can never finish: mark them aborted.
        self.aborted_stale = self.store.abort_stale_runs()
        self._workers = [
            threading.Thread(target=self._worker, name=f"run-worker-{i}", daemon=True)
            for i in range(self.max_concurrent_runs)
        ]
        for w in self._workers:
            w.start()

    # --- requests -----------------------------------------------------------------------------

    def validate(self, track_id, plant, roll, laps, vmax=None, seed=0, params=None, realtime=False,
                 robot_model=None, roll_model=None) -> RunRequest:
        """A RunRequest, or ServiceError: NotFound (404) for the track, InvalidInput (422) else."""
        track_id = _int(track_id, "track_id")
        if self.store.get_track(track_id) is None:
            raise NotFound(f"track {track_id} not found")
        if plant not in PLANTS:
            raise InvalidInput(f"unknown plant {plant!r} (available: {', '.join(PLANTS)})")
        roll = _bool(roll, "roll")
        if plant in REALTIME_ONLY and not _bool(realtime, "realtime"):
            raise InvalidInput(f"the {plant} plant is the robot itself: it runs on the wall clock (realtime: true)")
        laps = _int(laps, "laps")
        if not 1 <= laps <= MAX_LAPS:
            raise InvalidInput(f"laps must be between 1 and {MAX_LAPS}, got {laps}")
        seed = _int(seed, "seed")
        realtime = _bool(realtime, "realtime")
        if params is not None and not isinstance(params, dict):
            raise InvalidInput(f"params must be an object of parameter overrides, got {type(params).__name__}")
        try:
            p = with_overrides(Params(), params)
        except ParamsError as exc:
            raise InvalidInput(str(exc)) from None
        if vmax is not None:
            if isinstance(vmax, bool) or not isinstance(vmax, (int, float)) or not math.isfinite(vmax) or vmax <= 0:
                raise InvalidInput(f"vmax must be a positive speed in m/s, got {vmax!r}")
            p = with_overrides(p, {"mpc": {"bounds": {"v_max": float(vmax)}}})
        b = p.mpc.bounds
        if b.v_max <= b.v_min:
            raise InvalidInput(f"v_max ({b.v_max} m/s) must exceed v_min ({b.v_min} m/s)")
        if robot_model is not None and plant != "mujoco":
            raise InvalidInput(f"robot_model applies to the mujoco plant, not to {plant!r}")
        if roll_model is not None and plant != "bicycle":
            raise InvalidInput(f"roll_model applies to the bicycle plant, not to {plant!r}")
        if robot_model is not None:
            if not os.path.isfile(str(robot_model)):
                raise InvalidInput(f"robot model not found: {robot_model}")
        self.racelines.track(track_id, p)  # InvalidInput if the stored track cannot be raced
        return RunRequest(track_id, plant, roll, laps, seed, p, realtime,
                          str(robot_model) if robot_model is not None else None, roll_model)

    def start(self, track_id, plant, roll, laps, vmax=None, seed=0, params=None, realtime=False,
              robot_model=None, roll_model=None, notes: str = "") -> dict:
        """Validate, record the run (status queued, the exact parameters) and queue it."""
        req = self.validate(track_id, plant, roll, laps, vmax, seed, params, realtime, robot_model, roll_model)
        with self._lock:
            if self._closed:
                raise ServiceError("the run manager is shut down", 503)
            if self.store.get_track(req.track_id) is None:  # deleted since validate
                raise NotFound(f"track {req.track_id} not found")
            run = self.store.create_run(req.track_id, req.plant, req.roll, req.laps, req.params.mpc.bounds.v_max,
                                        req.seed, to_dict(req.params), self.code_version, realtime=req.realtime,
                                        notes=notes)
            self._active[run["id"]] = _Active(run["id"], req)
            self._queue.put(run["id"])
        return run

    def get(self, run_id: int) -> dict:
        run = self.store.get_run(run_id)
        if run is None:
            raise NotFound(f"run {run_id} not found")
        return run

    def status(self, run_id: int) -> dict:
        """The stored run, plus "live": {phase, laps_done, sim_time_s} while this process owns it."""
        run = dict(self.get(run_id))
        with self._lock:
            a = self._active.get(run_id)
            if a is not None and not a.final:
                run["live"] = {"phase": a.phase, "laps_done": a.laps_done, "sim_time_s": a.sim_time_s}
        return run

    def active_ids(self) -> list[int]:
        with self._lock:
            return [rid for rid, a in self._active.items() if not a.final]

    def subscribe(self, run_id: int | None = None):
        """A live `Subscription` (see live.py); for a run that already ended, just its final."""
        sub = self.live.subscribe(run_id)
        if run_id is not None:
            with self._lock:
                owned = run_id in self._active
            if not owned:
                run = self.get(run_id)
                if run["status"] in TERMINAL:
                    self.live.publish_final(run_id, run["status"], run.get("error"))
        return sub

    # --- stopping -----------------------------------------------------------------------------

    def _request_stop(self, a: _Active, reason: str) -> None:
        """Set the stop event; a run not yet driving is marked stopped right away."""
        with self._lock:
            if not a.stop.is_set():
                a.reason = reason
            a.stop.set()
            if a.phase in ("queued", "preparing"):
                self._finish(a, "stopped", error=f"{reason} (before it started driving)")

    def stop(self, run_id: int, wait_s: float = 1.0) -> dict:
        """Stop one run (queued: cancelled; running: ends within ~ms); the run dict after it."""
        with self._lock:
            a = self._active.get(run_id)
        if a is None:
            return self.get(run_id)  # not ours or already ended: nothing to stop
        self._request_stop(a, "stopped by the operator")
        a.done.wait(wait_s)
        return self.get(run_id)

    def estop(self, wait_s: float = 1.0) -> list[int]:
        """Emergency stop: every queued and running run at once; the ids it stopped."""
        with self._lock:
            targets = [a for a in self._active.values() if not a.final]
            for a in targets:  # every loop first, then the store writes for queued runs
                a.reason = "e-stop"
                a.stop.set()
            for a in targets:
                self._request_stop(a, "e-stop")
        deadline = time.monotonic() + wait_s
        for a in targets:
            a.done.wait(max(0.0, deadline - time.monotonic()))
        return [a.run_id for a in targets]

    def wait(self, run_id: int, timeout: float | None = None) -> dict:
        """Block until the run is terminal (or timeout); the stored run."""
        with self._lock:
            a = self._active.get(run_id)
        if a is not None:
            a.done.wait(timeout)
        return self.get(run_id)

    def shutdown(self, timeout: float = 10.0) -> None:
        """Stop every run, mark queued ones stopped, and join the worker threads."""
        with self._lock:
            self._closed = True
            targets = [a for a in self._active.values() if not a.final]
            for a in targets:
                a.reason = "server shut down"
                a.stop.set()
            for a in targets:
                self._request_stop(a, "server shut down")
        for _ in self._workers:
            self._queue.put(None)
        deadline = time.monotonic() + timeout
        for w in self._workers:
            w.join(max(0.0, deadline - time.monotonic()))

    # --- the worker ---------------------------------------------------------------------------

    def _finish(self, a: _Active, status: str, error: str | None = None, summary: dict | None = None) -> bool:
        """Write the terminal status once (whoever comes first: the worker or a stop)."""
        with self._lock:
            if a.final:
                return False
            a.final = True
            try:
                self.store.set_run_status(a.run_id, status, error=error, summary=clean(summary) if summary else None)
            finally:
                self._active.pop(a.run_id, None)
                a.done.set()
        self.live.publish_final(a.run_id, status, error)
        return True

    def _worker(self) -> None:
        while True:
            run_id = self._queue.get()
            if run_id is None:
                return
            with self._lock:
                a = self._active.get(run_id)
                if a is None or a.final or a.stop.is_set():
                    continue
                a.phase = "preparing"
                self.store.set_run_status(run_id, "running")
            self.live.publish(run_id, {"type": "status", "run_id": run_id, "status": "running"})
            try:
                self._execute(a)
            except Exception as exc:  # noqa: BLE001 - any failure ends the run as failed
                log.error("run %s failed:\n%s", run_id, traceback.format_exc())
                try:
                    self._finish(a, "failed", error=f"{type(exc).__name__}: {exc}")
                except Exception:  # noqa: BLE001 - the store itself failed; keep the worker alive
                    log.exception("could not record the failure of run %s", run_id)
                    with self._lock:
                        a.final = True
                        self._active.pop(run_id, None)
                        a.done.set()

    def _execute(self, a: _Active) -> None:
        req, run_id = a.req, a.run_id
        trk, rl, _ = self.racelines.ensure(req.track_id, req.params)
        if a.stop.is_set():
            return
        plant = make_plant(req.plant, req.params, seed=req.seed, roll_model=req.roll_model,
                           robot_model=req.robot_model)
        mpc = MPC(req.params, roll=req.roll)
        with self._lock:  # from here on a stop is the loop's to honor (it keeps completed laps)
            if a.stop.is_set() or a.final:
                return
            a.phase = "driving"

        rows: dict[str, list[float]] = {}
        base = 0  # global sample index of rows[...][0]: committed laps' samples are dropped
        count = 0
        live, every = self.live, self.sample_every

        def on_sample(row: dict) -> None:
            nonlocal count
            for k, v in row.items():
                col = rows.get(k)
                if col is None:
                    col = rows[k] = [None] * (count - base)  # a column that appears late
                col.append(v)
            if count % every == 0 and live.has_subscribers(run_id):
                live.publish(run_id, {"type": "sample", "run_id": run_id, "lap": a.laps_done + 1,
                                      "sample": clean(row)})
            count += 1
            a.sim_time_s = row["t"]

        def on_lap(lap: Lap) -> None:
            nonlocal base
            i0, i1 = lap.i_start - base, lap.i_end - base
            cols = {k: v[i0:i1] for k, v in rows.items()}
            local = dataclasses.replace(lap, i_start=0, i_end=i1 - i0)
            row = clean(lap_table(cols, [local])[0])
            self.store.add_lap(run_id, row, cols)  # one transaction: the lap row and its samples
            for v in rows.values():
                del v[:i1]
            base = lap.i_end
            a.laps_done = lap.lap
            live.publish(run_id, {"type": "lap", "run_id": run_id, "lap": row})

        def on_plan(plan) -> None:
            # The MPC's predicted path z_{k..k+N|k} for the live view (not stored).
            if live.has_subscribers(run_id):
                live.publish(run_id, {"type": "plan", "run_id": run_id, "t": plan.t,
                                      "x": clean(plan.Z[:, 0]), "y": clean(plan.Z[:, 1])})

        result = run_laps(trk, rl, plant, req.params, roll=req.roll, laps=req.laps,
                          clock="realtime" if req.realtime else "lockstep", seed=req.seed, mpc=mpc,
                          stop=a.stop, on_sample=on_sample, on_lap=on_lap, on_plan=on_plan)
        status = RESULT_STATUS.get(result.status, "failed")
        error = None
        if result.status == "rollover":
            ev = next((e for e in result.events if e["kind"] == "rollover"), None)
            error = "rollover" + (f" at t = {ev['t']:.2f} s: {ev['detail']}" if ev else "")
        elif result.status == "timeout":
            error = (f"timeout: {len(result.laps)} of {req.laps} laps in "
                     f"{result.summary.get('sim_time_s', 0.0):.1f} s of simulated time")
        elif result.status == "stopped":
            error = a.reason
        elif result.status == "link_lost":
            ev = next((e for e in result.events if e["kind"] == "link_lost"), None)
            error = ev["detail"] if ev else "robot link lost"
        elif status == "failed":
            error = f"unexpected loop status {result.status!r}"
        if rows and len(next(iter(rows.values()))):
            # Samples after the last committed lap, with no lap row: the lap in progress when
            # the run ended (stop, rollover, timeout), or a completed run's finish-line sample,
            # without which the last lap's crossing is not in the stored telemetry.
            try:
                self.store.add_samples(run_id, a.laps_done + 1, rows)
            except Exception:  # noqa: BLE001 - the completed laps and the status matter more
                log.exception("could not save the last samples of run %s", run_id)
        summary = dict(result.summary)
        summary.update(raceline_lap_time_s=rl.lap_time_s, track_length_m=trk.length_m,
                       events=result.events[:200], n_events=len(result.events))
        self._finish(a, status, error=error, summary=summary)
