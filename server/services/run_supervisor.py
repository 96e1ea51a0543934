"""One run's supervision: the run process's messages relayed until it ends, and how it ended.

While the process runs, its live samples and plans go to the live hub (only when someone
watches), its laps with their samples and the tail of the run to the store writer (a lap goes
out live once it is stored), its stages (`stage`: the out-lap, lap k of n) to the run's live state and
to live watchers as status messages. The process's death is seen at once (<= POLL_S): the run ends
`failed` with the exit code or signal, its committed laps stay. A process that does not end
within STOP_GRACE_S of a stop is killed. Ends of `run_laps` map to run statuses (run_end's
RESULT_STATUS). The supervisor returns the run's record; the run manager writes it.

`RunRequest` (a validated start request) and `ActiveRun` (a run the manager owns, what its
stop and supervision share) live here beside it.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field
from types import SimpleNamespace

from controller.params import Params
from server.services.executor import RunHandle, exit_reason
from server.services.live import LiveHub
from server.services.run_end import RESULT_STATUS, run_error
from server.services.writer import StoreWriter

log = logging.getLogger(__name__)

STOP_GRACE_S = 15.0  # a run process still there this long after a stop is killed
POLL_S = 0.1  # the supervisor's read time-out: a dead process is seen within this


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
    ros2: bool = False  # published on ROS 2 beside it (controller.link.ros2_bridge)


@dataclass
class ActiveRun:
    """A run the manager owns (queued or running); dropped once its status is terminal."""

    run_id: int
    req: RunRequest
    stop: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    phase: str = "queued"  # queued | preparing | driving
    final: bool = False
    laps_done: int = 0
    sim_time_s: float = 0.0
    reason: str = "stopped by the operator"
    estop: bool = False
    stop_at: float | None = None
    handle: RunHandle | None = None
    # Where its long work is (controller.run_process.stage): raceline, mpc_build, out_lap, lap.
    stage: dict | None = None
    stage_sent: tuple = ()  # (name, k, monotonic time) of the last stage published live


STAGE_LIVE_S = 0.2  # within one stage, a live status message at most this often (the run process sends <= 4 a second)


class RunSupervisor:
    """Relays run processes' messages to `live` and `writer`; `lock` guards an ActiveRun's phase
    (the manager's lock)."""

    def __init__(self, store, writer: StoreWriter, live: LiveHub, lock: threading.RLock):
        self.store, self.writer, self.live, self._lock = store, writer, live, lock

    def stage(self, a: ActiveRun, stage: dict) -> None:
        """The run's stage now (GET /api/runs/{id}'s live field), and to live watchers as a
        status message: a new stage at once, the same one's progress at most every STAGE_LIVE_S."""
        with self._lock:
            if a.final:
                return
            a.stage = stage
        key, now = (stage.get("name"), stage.get("k")), time.monotonic()
        sent = a.stage_sent
        if sent and sent[:2] == key and now - sent[2] < STAGE_LIVE_S and stage.get("fraction") != 1.0:
            return  # a stage's end (fraction 1) always goes out
        a.stage_sent = (*key, now)
        if self.live.has_subscribers(a.run_id):
            self.live.publish(a.run_id, {"type": "status", "run_id": a.run_id, "status": "running", "stage": stage})

    def supervise(self, a: ActiveRun, h: RunHandle, trk, rl) -> tuple[str, str | None, dict | None]:
        """Relay the process's messages until it ends; (status, error, summary) of the run."""
        outcome: dict | None = None
        dead_since: float | None = None
        while True:
            try:
                msg = h.recv(POLL_S)
            except (EOFError, OSError):
                break  # the process has ended and everything it sent is read
            except Exception:  # noqa: BLE001 - a message that cannot be read: the run cannot be trusted
                log.exception("run %s: unreadable message from the run process", a.run_id)
                h.kill()
                continue
            if msg is None:
                now = time.monotonic()
                if not h.is_alive():
                    dead_since = dead_since or now
                    if now - dead_since > 1.0:
                        break
                elif a.stop_at is not None and now - a.stop_at > STOP_GRACE_S:
                    log.error("run %s: the process did not end %.0f s after the stop: killed", a.run_id, STOP_GRACE_S)
                    h.kill()
                continue
            try:
                if self._on_message(a, msg):
                    outcome = msg
                    break
            except Exception:  # noqa: BLE001 - the relay goes on
                log.exception("run %s: message %s", a.run_id, msg.get("type") if isinstance(msg, dict) else msg)
        if not h.join(5.0):  # after its result the process only closes down
            h.kill()
            h.join(5.0)
        code = h.exitcode
        if outcome is None:
            why = getattr(h, "end_reason", None) or exit_reason(code)  # a Ray actor's: Ray's words
            return "failed", f"run process died ({why})", None
        if outcome["type"] == "error":
            log.error("run %s failed in its process:\n%s", a.run_id, outcome.get("traceback", ""))
            return "failed", outcome["error"], None
        result = SimpleNamespace(status=outcome["status"], events=outcome.get("events", []),
                                 laps=[None] * int(outcome.get("n_laps", 0)), summary=outcome.get("summary", {}))
        status = RESULT_STATUS.get(result.status, "failed")
        error = run_error(result, a.req.laps, "e-stop" if a.estop else outcome.get("stopped_by") or a.reason)
        summary = dict(result.summary)
        summary.update(raceline_lap_time_s=rl.lap_time_s, track_length_m=trk.length_m, events=result.events,
                       n_events=outcome.get("n_events", len(result.events)),
                       live_dropped=outcome.get("live_dropped", 0))
        return status, error, summary

    def _on_message(self, a: ActiveRun, msg: dict) -> bool:
        """Relay one message; True for the last one (result or error)."""
        kind, run_id = msg.get("type"), a.run_id
        if kind == "samples":
            rows = msg["rows"]
            if rows:
                a.sim_time_s = rows[-1]["t"]
            if self.live.has_subscribers(run_id):
                for row in rows:
                    self.live.publish(run_id, {"type": "sample", "run_id": run_id, "lap": msg["lap"], "sample": row})
        elif kind == "plan":
            if self.live.has_subscribers(run_id):
                self.live.publish(run_id, {"type": "plan", "run_id": run_id, "t": msg["t"], "x": msg["x"],
                                           "y": msg["y"]})
        elif kind == "lap":
            row, cols = msg["lap"], msg["samples"]
            a.laps_done = row["lap"]

            def lap_stored(stored, exc, row=row):
                # A retried write whose first try did commit reads as a conflict: stored all the same.
                if exc is None or "already has lap" in str(exc):
                    self.live.publish(run_id, {"type": "lap", "run_id": run_id, "lap": row})

            self.writer.submit(f"run {run_id} lap {row['lap']}", lambda: self.store.add_lap(run_id, row, cols),
                               lap_stored)
        elif kind == "tail":
            lap, cols = msg["lap"], msg["samples"]
            self.writer.submit(f"run {run_id} last samples", lambda: self.store.add_samples(run_id, lap, cols))
        elif kind == "stage":
            self.stage(a, msg["stage"])
        elif kind == "driving":
            with self._lock:
                if not a.final:
                    a.phase = "driving"
        elif kind in ("result", "error"):
            return True
        return False
