"""The run manager: owns the server's runs and supervises their run processes.

A run goes queued -> running -> completed | stopped | aborted | failed, and the store has its
status. `max_concurrent_runs` worker threads take queued runs in order (at most
`max_queued_runs` wait: past that `start` raises TooBusy, 429). A start request's parameters
are built and checked by `controller.run_build` (the CLI's rules and words). A worker prepares
the run (track, raceline from the store or optimized and saved), starts it on the executor (by
default, `settings.executor` "local", `LocalProcessExecutor`: each run, its loop, MPC thread,
low level and plant, in its own OS process running `controller.run_process.run_process`;
"thread": `ThreadExecutor`, the same on a thread of the server's process; "ray":
`RayExecutor`, an actor per run on a Ray cluster), and then supervises it
(`server.services.run_supervisor`: live samples and plans to `self.live`; laps with their
samples, the tail and the terminal status to the store writer; a dead process seen at once).

Database writes happen on one writer thread (`server.services.writer.StoreWriter`), in order
(a run's laps before its terminal status), so neither a run process nor stop / e-stop ever
waits for the database. While the database is unavailable writes wait in the writer's buffer
and are retried until it is back (nothing is dropped); queued runs wait for it too, then
start; `health()` says `degraded` with the reason. Nothing here lets a database error kill a
thread.

Stopping: `stop`/`estop` signal the run process first (no lock, no database: its loop ends at
the next plant tick, the plant gets end_run), then do the bookkeeping; a queued or preparing run
is marked stopped at once; a process not ended STOP_GRACE_S after a stop is killed. How a run
ended maps to its status by run_end's RESULT_STATUS.

Health and heartbeat: `server.services.run_health` (the store probe, `runs.heartbeat_at` of the
active runs; `Store.abort_stale_runs` aborts only runs of no live owner). Live telemetry goes to
`self.live` (a `LiveHub`): status (with the run's `stage`: controller.run_process.stage),
sample, lap, plan and final messages; `status()`'s live field has the newest stage.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import traceback

from controller.jsonsafe import clean
from controller.link.ros2_topics import ros2_on
from controller.params import ParamsError, to_dict
from controller.raceline.files import raceline_to_dict
from controller.registry import REALTIME_ONLY, check_plant_options
from controller.run_build import build_run_params
from controller.run_inputs import check_int, parse_on_off
from controller.runfile import code_version
from controller.run_process import RunSpec

from server.db.models import ACTIVE_STATUSES, RUN_STATUSES, TERMINAL_STATUSES  # noqa: F401 - the lifecycle, for webui
from server.errors import InvalidInput, NotFound, ServiceError, TooBusy, Unavailable
from server.services.executor import Executor, RunHandle, make_executor
from server.services.live import LiveHub
from server.services.racelines import Racelines
from server.services.run_health import Housekeeper, health_report
from server.services.run_supervisor import ActiveRun, RunRequest, RunSupervisor
from server.services.writer import StoreWriter
from server.settings import Settings

log = logging.getLogger(__name__)

DB_RETRY_S = 1.0  # a queued run waiting for the database looks again this often


class RunManager:
    def __init__(self, store, settings: Settings | None = None, live: LiveHub | None = None, racelines: Racelines | None = None,
                 sample_every: int = 1, executor: Executor | None = None, mpc_factory: str | None = None):
        """`settings`: workers, queue, heartbeats, the run processes' priority and dead-man, the
        executor (None: `Settings.defaults()`, never the environment's).

        sample_every: publish every n-th telemetry sample live (1: all, 50 Hz simulated).
        executor: where runs execute (default: the one `settings.executor` names, "local": a
        LocalProcessExecutor, a process per run; "thread": a ThreadExecutor, in this process).
        mpc_factory: "module:callable(params, roll=...)" the run processes build their MPC with
        (default controller.mpc.solver.MPC); for experiments and tests.
        """
        self.store = store
        settings = settings if settings is not None else Settings.defaults()
        self.max_concurrent_runs, self.max_queued_runs = settings.max_concurrent_runs, settings.max_queued_runs
        self.heartbeat_s, self.heartbeat_timeout_s = settings.heartbeat_s, settings.heartbeat_timeout_s
        self.live = live or LiveHub()
        self.racelines = racelines or Racelines(store)
        self.sample_every, self.mpc_factory = max(1, int(sample_every)), mpc_factory
        self.run_priority, self.deadman_s = settings.run_priority, settings.deadman_s
        self.executor = executor or make_executor(settings.executor, settings)
        self.code_version = code_version()
        self._lock = threading.RLock()
        self._active: dict[int, ActiveRun] = {}
        self._handles: dict[int, RunHandle] = {}  # every run process not yet reaped
        self._reserved = 0  # start() calls between the queue check and the queue
        self._queue: queue.Queue[int | None] = queue.Queue()
        self._closed = False
        # Runs a dead process left queued or running can never finish: mark them aborted
        # (runs with a fresh heartbeat belong to a live owner, e.g. another server: spared).
        self.aborted_stale = self.store.abort_stale_runs(heartbeat_timeout_s=self.heartbeat_timeout_s)
        self.writer = StoreWriter(store)
        self._supervisor = RunSupervisor(store, self.writer, self.live, self._lock)
        self._housekeeper = Housekeeper(store, self.heartbeat_s, self.active_ids)
        self._workers = [threading.Thread(target=self._worker, name=f"run-worker-{i}", daemon=True)
                         for i in range(self.max_concurrent_runs)]
        for w in self._workers:
            w.start()
        self._housekeeper.start()

    # --- requests -----------------------------------------------------------------------------

    def validate(self, track_id, plant, roll, laps, v_max=None, seed=0, params=None, realtime=False,
                 robot_model=None, roll_model=None, ros2=None, *, lowlevel=None, policy=None, onboard=None,
                 mocap=None) -> RunRequest:
        """A RunRequest, or ServiceError: NotFound (404) for the track, InvalidInput (422) else.
        ros2: None for the plant's default (on for go2w), as `rollrace run --ros2/--no-ros2`.
        lowlevel, policy, onboard, mocap: as `rollrace run --lowlevel/--policy/--onboard/--mocap` (win over params).
        Every rule is controller's (run_build, run_inputs, registry): the CLI says the same words."""
        if isinstance(track_id, bool) or not isinstance(track_id, int):
            raise InvalidInput(f"track_id must be an integer, got {track_id!r}")
        if self.store.get_track(track_id) is None:
            raise NotFound(f"track {track_id} not found")
        try:
            check_plant_options(plant, roll_model, robot_model)
            roll = parse_on_off(roll, "roll")
            realtime = parse_on_off(realtime, "realtime")
            ros2 = ros2_on(None if ros2 is None else parse_on_off(ros2, "ros2"), plant)
            if plant in REALTIME_ONLY and not realtime:
                raise ParamsError(f"the {plant} plant is the robot itself: it runs on the wall clock (realtime: true)")
            laps = check_int(laps, "laps")
            seed = check_int(seed, "seed")
            p = build_run_params(overrides=params, v_max=v_max, plant=plant, lowlevel=lowlevel, policy=policy,
                                 onboard=onboard, mocap=mocap)
        except ParamsError as exc:
            raise InvalidInput(str(exc)) from None
        self.racelines.track(track_id, p)  # InvalidInput if the stored track cannot be raced
        return RunRequest(track_id, plant, roll, laps, seed, p, realtime,
                          str(robot_model) if robot_model is not None else None, roll_model, ros2=ros2)

    def start(self, track_id, plant, roll, laps, v_max=None, seed=0, params=None, realtime=False,
              robot_model=None, roll_model=None, notes: str = "", ros2=None, *, lowlevel=None,
              policy=None, onboard=None, mocap=None) -> dict:
        """Validate, record the run (status queued, the exact parameters) and queue it.
        TooBusy (429) when max_queued_runs runs are already waiting for a worker."""
        req = self.validate(track_id, plant, roll, laps, v_max, seed, params, realtime, robot_model, roll_model,
                            ros2=ros2, lowlevel=lowlevel, policy=policy, onboard=onboard, mocap=mocap)
        with self._lock:
            if self._closed:
                raise ServiceError("the run manager is shut down", 503)
            waiting = self._reserved + sum(1 for a in self._active.values() if a.phase == "queued" and not a.final)
            if waiting >= self.max_queued_runs:
                raise TooBusy(f"{waiting} runs are already queued (the limit, ROLLRACE_MAX_QUEUED_RUNS, is "
                              f"{self.max_queued_runs}); try again when one has started")
            self._reserved += 1
        try:  # the store outside the lock: a slow database never holds up stop or e-stop
            if self.store.get_track(req.track_id) is None:  # deleted since validate
                raise NotFound(f"track {req.track_id} not found")
            run = self.store.create_run(req.track_id, req.plant, req.roll, req.laps, req.params.mpc.bounds.v_max,
                                        req.seed, to_dict(req.params), self.code_version, realtime=req.realtime,
                                        notes=notes)
        except BaseException:
            with self._lock:
                self._reserved -= 1
            raise
        try:
            self.store.heartbeat([run["id"]])  # owned and alive from the start
        except ServiceError:
            pass  # the housekeeper's next beat
        a = ActiveRun(run["id"], req)
        with self._lock:  # reserved until it counts as queued: no moment when it is neither
            self._reserved -= 1
            closed = self._closed
            self._active[a.run_id] = a
            if not closed:
                self._queue.put(a.run_id)
        if closed:
            self._finish(a, "stopped", error="server shut down (before it started driving)")
        return run

    def get(self, run_id: int) -> dict:
        run = self.store.get_run(run_id)
        if run is None:
            raise NotFound(f"run {run_id} not found")
        return run

    def status(self, run_id: int) -> dict:
        """The stored run, plus "live": {phase, laps_done, sim_time_s, stage} while this process owns it."""
        run = dict(self.get(run_id))
        with self._lock:
            a = self._active.get(run_id)
            if a is not None and not a.final:
                run["live"] = {"phase": a.phase, "laps_done": a.laps_done, "sim_time_s": a.sim_time_s,
                              "stage": a.stage}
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
                if run["status"] in TERMINAL_STATUSES:
                    self.live.publish_final(run_id, run["status"], run.get("error"))
        return sub

    # --- stopping -----------------------------------------------------------------------------

    @staticmethod
    def _signal(h: RunHandle | None, estop: bool) -> None:
        if h is None:
            return
        try:
            h.estop() if estop else h.stop()
        except Exception:  # noqa: BLE001 - a handle that cannot be signalled is killed by its supervisor
            log.exception("could not signal run process %s", getattr(h, "run_id", "?"))

    def _request_stop(self, a: ActiveRun, reason: str, estop: bool = False) -> None:
        """Signal the run process (first), then the bookkeeping: a run not yet driving is
        marked stopped right away."""
        self._signal(a.handle, estop)
        with self._lock:
            if not a.stop.is_set():
                a.reason = reason
                a.stop_at = time.monotonic()
            a.estop = a.estop or estop
            a.stop.set()
            h = a.handle  # registered meanwhile: the worker signals it too, twice is harmless
            if a.phase in ("queued", "preparing"):
                self._finish(a, "stopped", error=f"{reason} (before it started driving)")
        self._signal(h, estop)

    def stop(self, run_id: int, wait_s: float = 1.0) -> dict:
        """Stop one run (queued: cancelled; running: ends within ~ms); the run dict after it."""
        a = self._active.get(run_id)  # no lock before the signal
        if a is None:
            return self.get(run_id)  # not ours or already ended: nothing to stop
        self._request_stop(a, "stopped by the operator")
        a.done.wait(wait_s)
        return self.get(run_id)

    def estop(self, wait_s: float = 1.0) -> list[int]:
        """Emergency stop: every run process is signalled before any lock or database access;
        then queued runs are cancelled and the records written (by the writer). Waits up to
        wait_s for the processes to end and the records to be stored; the ids it stopped."""
        handles = list(self._handles.values())
        for h in handles:  # every process first: no lock, no database
            self._signal(h, True)
        targets = [a for a in list(self._active.values()) if not a.final]
        for a in targets:
            self._request_stop(a, "e-stop", estop=True)
        deadline = time.monotonic() + wait_s
        for h in handles:
            h.join(max(0.0, deadline - time.monotonic()))
        for a in targets:
            a.done.wait(max(0.0, deadline - time.monotonic()))
        return [a.run_id for a in targets]

    def wait(self, run_id: int, timeout: float | None = None) -> dict:
        """Block until the run is terminal and recorded (or timeout); the stored run."""
        a = self._active.get(run_id)
        if a is not None:
            a.done.wait(timeout)
        return self.get(run_id)

    def processes(self) -> dict[int, RunHandle]:
        """The run processes not yet reaped, by run id."""
        return dict(self._handles)

    def threads(self) -> list[threading.Thread]:
        """The manager's own threads (workers, the store writer, the housekeeper)."""
        return [*self._workers, self.writer.thread, self._housekeeper.thread]

    def database_away(self) -> str | None:
        """Why the store's last probe failed (None: it answers); no query (server.api.heavy_gate)."""
        return self._housekeeper.database_away()

    def health(self) -> dict:
        """{"status": "ok" | "degraded", "reason", "db", "runs"} (run_health.health_report): no query."""
        return health_report(self._housekeeper.probe, self.writer, self.threads(), closed=self._closed,
                             active=len(self.active_ids()), processes=len(self._handles))

    def shutdown(self, timeout: float = 10.0) -> None:
        """Stop every run, mark queued ones stopped, join the workers, reap every run process,
        and write what the writer still holds (for at most the time left)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            self._closed = True
        for h in list(self._handles.values()):
            self._signal(h, False)
        for a in [a for a in list(self._active.values()) if not a.final]:
            self._request_stop(a, "server shut down")
        for _ in self._workers:
            self._queue.put(None)
        for w in self._workers:
            w.join(max(0.0, deadline - time.monotonic()))
        for rid, h in list(self._handles.items()):  # a worker that did not end: no process outlives us
            h.kill()
            h.close()
            self._handles.pop(rid, None)
        self._housekeeper.close(5)
        self.writer.close(max(1.0, deadline - time.monotonic()))

    # --- the worker ---------------------------------------------------------------------------

    def _finish(self, a: ActiveRun, status: str, error: str | None = None, summary: dict | None = None) -> bool:
        """Record the terminal status once (whoever comes first: the supervisor or a stop).

        The final goes out live at once, from memory (a database that is locked or down never
        holds up what the live view says); the writer stores it after the run's laps, then
        `done` is set."""
        with self._lock:
            if a.final:
                return False
            a.final = True
            self._active.pop(a.run_id, None)
        summary = clean(summary) if summary else None
        self.live.publish_final(a.run_id, status, error)

        def write():
            return self.store.set_run_status(a.run_id, status, error=error, summary=summary)

        def recorded(_result, exc):
            if exc is not None:
                log.error("run %s: terminal status %s not stored: %s", a.run_id, status, exc)
            a.done.set()

        self.writer.submit(f"run {a.run_id} -> {status}", write, recorded)
        return True

    def _worker(self) -> None:
        while True:
            run_id = self._queue.get()
            if run_id is None:
                return
            try:
                self._take(run_id)
            except Exception:  # noqa: BLE001 - a worker never dies
                log.exception("run worker: run %s", run_id)

    def _take(self, run_id: int) -> None:
        with self._lock:
            a = self._active.get(run_id)
            if a is None or a.final or a.stop.is_set():
                return
            a.phase = "preparing"
        self.writer.submit(f"run {run_id} -> running", lambda: self.store.set_run_status(run_id, "running"))
        self.live.publish(run_id, {"type": "status", "run_id": run_id, "status": "running"})
        try:
            prepared = self._prepare(a)
            if prepared is None:
                return  # stopped while preparing (already recorded)
            spec, trk, rl = prepared
            self._supervisor.stage(a, {"name": "mpc_build"})  # the run process's first job
            handle = self.executor.start(spec)
        except Exception as exc:  # noqa: BLE001 - any failure ends the run as failed
            log.error("run %s failed:\n%s", run_id, traceback.format_exc())
            self._finish(a, "failed", error=" ".join(f"{type(exc).__name__}: {exc}".split()))
            return
        with self._lock:
            self._handles[run_id] = handle
            a.handle = handle
            stopped = a.stop.is_set()
        if stopped:
            self._signal(handle, a.estop)
        try:
            self._finish(a, *self._supervisor.supervise(a, handle, trk, rl))
        finally:
            self._handles.pop(run_id, None)
            handle.close()

    def _prepare(self, a: ActiveRun):
        """(RunSpec, track, raceline), or None when the run was stopped meanwhile. While the
        database is unavailable the run waits (it stays queued in the store) and looks again."""
        req = a.req

        def planning(fraction: float, detail: str) -> None:  # the raceline's solver, as it goes
            self._supervisor.stage(a, {"name": "raceline", "fraction": round(float(fraction), 3), "detail": detail})

        while True:
            if a.stop.is_set() or a.final:
                return None
            try:
                row = self.racelines.track_row(req.track_id)
                trk, rl, _ = self.racelines.ensure(req.track_id, req.params, progress=planning)
                break
            except Unavailable as exc:
                log.warning("run %s waits for the database: %s", a.run_id, exc)
                a.stop.wait(DB_RETRY_S)
        spec = RunSpec(run_id=a.run_id, track=row["data"], track_name=row["name"], raceline=raceline_to_dict(rl),
                       params=to_dict(req.params), plant=req.plant, roll=req.roll, laps=req.laps,
                       clock="realtime" if req.realtime else "lockstep", seed=req.seed,
                       robot_model=req.robot_model, roll_model=req.roll_model, sample_every=self.sample_every,
                       mpc_factory=self.mpc_factory, priority=self.run_priority, deadman_s=self.deadman_s,
                       ros2=req.ros2)
        if a.stop.is_set() or a.final:
            return None
        return spec, trk, rl
