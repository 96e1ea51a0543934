"""Runs as Ray actors: `RayExecutor` starts each `RunSpec` as an actor (one CPU) on a Ray
cluster and hands back a `RayRunHandle` with the `RunHandle` protocol of `executor.py`.

Chosen by `ROLLRACE_EXECUTOR=ray`; `ROLLRACE_RAY_ADDRESS` (else Ray's own `RAY_ADDRESS`) names
the cluster, neither: a local `ray.init()`. Only this module imports Ray, and only
`make_executor("ray")` imports this module, so the default executors need no Ray.

The actor runs `controller.run_process.run_process` unchanged, on one of its threads, writing to
an in-actor `_Mailbox` instead of a pipe, so a run gives the messages a run process gives, in
the same order, and the same stop path: `stop` / `estop` set the events `run_process` watches
(the loop ends at its next tick, the plant gets end_run).

Transport: the handle long-polls the actor's `take` method, which returns every message
waiting (up to `batch`) as soon as there is one, or an empty list after `wait_s`; one call is
kept in flight across `recv`s, and each acknowledges what the last one brought. Chosen over `ray.util.queue.Queue` because:
- no second actor per run (a Queue is an actor of its own: one more process, and its life is
  not the run's, so a dead run would not show on it);
- a dead actor or node fails the pending `take` (and the `run` call) with RayActorError, which
  the handle turns into the end of the stream with the reason, as a pipe gives EOF on death;
  ActorUnavailableError (unreachable for now) is not a death: the handle asks again until the
  actor answers or Ray declares it dead. The reason is ours (`death_words`: "its node is gone",
  "its worker process died"), decided by the cluster's view of the actor's node where Ray's
  wording varies with the moment it noticed, and ends with Ray's own text;
- one RPC carries a batch (a lockstep lap makes ~100 messages/s of sim time), and the
  mailbox's bound (a full one blocks `run_process`'s sender thread, whose outbox then drops
  live-view messages, never laps) applies the pipe's back-pressure across the network;
- the polls are the supervisor's heartbeat: nothing polled for `orphan_s` -> the run stops
  (the robot is damped), as a run process stops when its supervisor goes.

A threaded actor (max_concurrency 6) lets `take`, `outcome`, `where`, `stop` and `estop` run while `run` drives.
`estop()` only submits the actor call (`.remote()` queues it and returns): it never waits.
"""

from __future__ import annotations

import os
import signal
import threading
import time
import traceback
from collections import deque
from typing import Any

import ray
from ray.exceptions import ActorUnavailableError, NodeDiedError, RayActorError, RayError

from controller.run_process import RunSpec, run_process
from controller.run_process.run import raise_priority

BATCH = 256  # messages per take at most
TAKE_WAIT_S = 0.5  # how long one take waits for a message on the actor
MAILBOX = 256  # messages the actor holds before run_process's sender waits
ORPHAN_S = 30.0  # no poll for this long: the supervisor is gone, the run stops
ASK_AGAIN_S = 0.25  # an unreachable actor is asked for the run's end at most this often


class _Mailbox:
    """The run's `conn`: `send` / `close` for run_process, `take` for the supervisor.

    Messages are numbered and kept until the supervisor acknowledges them (`take(after=n)`
    drops 1..n), so a take whose answer was lost on the way (ActorUnavailableError) is
    answered again by the next one: no lap is lost to a network blip."""

    def __init__(self, maxlen: int = MAILBOX):
        self.items: deque[tuple[int, Any]] = deque()  # (seq, message), not yet acknowledged
        self.seq = 0
        self.maxlen = max(1, maxlen)
        self.cond = threading.Condition()
        self.closed = False  # the writer's end
        self.abandoned = False  # the reader's end: nobody will read (a broken pipe to the run)
        self.last_take = time.monotonic()

    def send(self, msg: Any) -> None:
        with self.cond:
            self.cond.wait_for(lambda: len(self.items) < self.maxlen or self.abandoned or self.closed)
            if self.abandoned or self.closed:
                raise BrokenPipeError("the supervisor is gone")
            self.seq += 1
            self.items.append((self.seq, msg))
            self.cond.notify_all()

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def abandon(self) -> None:
        with self.cond:
            self.abandoned = True
            self.items.clear()
            self.cond.notify_all()

    def take(self, after: int, wait_s: float, batch: int) -> tuple[list[tuple[int, Any]], bool]:
        """([(seq, message)], eof) past `after` (what the reader has): eof once the writer
        closed and this answer holds everything left."""
        with self.cond:
            self.last_take = time.monotonic()
            while self.items and self.items[0][0] <= after:
                self.items.popleft()
            self.cond.notify_all()  # room for the sender
            self.cond.wait_for(lambda: self.items or self.closed, wait_s)
            out = [self.items[i] for i in range(min(batch, len(self.items)))]
            return out, self.closed and len(out) == len(self.items)


class RunActor:
    """One run on a Ray worker (wrapped with `ray.remote` by `RayExecutor`)."""

    def __init__(self, spec: RunSpec, orphan_s: float = ORPHAN_S):
        self.spec, self.orphan_s = spec, orphan_s
        self.box = _Mailbox()
        self.stop_event, self.estop_event = threading.Event(), threading.Event()
        self.estop_at: float | None = None  # time.time() the e-stop reached the actor
        self._ended = threading.Event()
        self._outcome: dict | None = None

    def where(self) -> dict:
        ctx = ray.get_runtime_context()
        return {"pid": os.getpid(), "node_id": ctx.get_node_id(), "actor_id": ctx.get_actor_id()}

    def run(self) -> dict:
        """Drive the run to its end; {"code", "ended_at", "estop_at"} (wall clock, time.time)."""
        self.spec.extra["scheduling"] = raise_priority(self.spec)  # this thread and the run's
        done = threading.Event()
        threading.Thread(target=self._watch_supervisor, args=(done,), name="run-orphan-watch", daemon=True).start()
        code = 0
        try:
            run_process(self.spec, self.box, self.stop_event, self.estop_event)
        except BaseException:  # noqa: BLE001 - reported as the exit code, as a process's
            traceback.print_exc()
            code = 1
        finally:
            done.set()
            self.box.close()
        self._outcome = {"code": code, "ended_at": time.time(), "estop_at": self.estop_at}
        self._ended.set()
        return self._outcome

    def outcome(self) -> dict:
        """run()'s value, once the run has ended (waits for it): for a supervisor whose answer
        to the run call was lost on the way."""
        self._ended.wait()
        return self._outcome

    def _watch_supervisor(self, done: threading.Event) -> None:
        while not done.wait(1.0):
            if time.monotonic() - self.box.last_take > self.orphan_s:
                self.stop_event.set()  # nobody reads: stop, the plant gets end_run
                self.box.abandon()
                return

    def take(self, after: int = 0, wait_s: float = TAKE_WAIT_S, batch: int = BATCH) -> tuple[list, bool]:
        return self.box.take(after, wait_s, batch)

    def stop(self) -> None:
        self.stop_event.set()

    def estop(self) -> None:
        self.estop_at = time.time()
        self.estop_event.set()
        self.stop_event.set()


class RayRunHandle:
    """A run as a Ray actor, seen as a run process: recv, liveness, exitcode, kill, join."""

    def __init__(self, run_id: int, actor, take_wait_s: float = TAKE_WAIT_S, batch: int = BATCH):
        self.run_id, self.actor = run_id, actor
        self.take_wait_s, self.batch = take_wait_s, batch
        self.done_ref = actor.run.remote()  # resolves when the run ends, fails when the actor dies
        self._where_ref = actor.where.remote()  # its node, for the words of a death
        self._asked_at = -float("inf")
        self._buf: deque = deque()
        self._seq = 0  # the last message received (the next take acknowledges it)
        self._pending = None  # the take in flight
        self._eof = False
        self._outcome: dict | None = None  # run()'s value, once ended
        self.end_reason: str | None = None  # why it ended, when it did not end by itself
        self._killed = False
        self._closed = False

    # --- signals: submit and return (the actor call is queued, never awaited)
    def stop(self) -> None:
        self.actor.stop.remote()

    def estop(self) -> None:
        self.actor.estop.remote()

    # --- liveness
    def _settle(self, timeout: float | None) -> bool:
        """Whether the run has ended (wait up to `timeout` for it); its outcome recorded."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while self._outcome is None:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            ready, _ = ray.wait([self.done_ref], timeout=left)
            if not ready:
                return False
            try:
                self._outcome = ray.get(self.done_ref)
            except ActorUnavailableError:  # unreachable for now, maybe not dead: ask for the end again
                if not self._ask_again(deadline):
                    return False
            except RayError as exc:  # the actor, its worker or its node died (or we killed it)
                self._died(exc)
        return True

    def _ask_again(self, deadline: float | None) -> bool:
        """done_ref anew (the actor's outcome call), at most every ASK_AGAIN_S; False when the
        deadline comes first."""
        wait = self._asked_at + ASK_AGAIN_S - time.monotonic()
        if wait > 0:
            if deadline is not None and time.monotonic() + wait > deadline:
                return False
            time.sleep(wait)
        self._asked_at = time.monotonic()
        self.done_ref = self.actor.outcome.remote()
        return True

    def _died(self, exc: BaseException) -> None:
        if self._outcome is None:
            code = -signal.SIGKILL if self._killed else 1
            self._outcome = {"code": code, "ended_at": None, "estop_at": None}
        if self.end_reason is None:
            self.end_reason = "killed (ray.kill)" if self._killed else death_words(exc, self._node_alive())

    def _node_alive(self) -> bool | None:
        """Whether the cluster holds the actor's node alive (None: not known)."""
        try:
            ready, _ = ray.wait([self._where_ref], timeout=0)
            if not ready:
                return None
            node = ray.get(self._where_ref)["node_id"]
            return next((bool(n["Alive"]) for n in ray.nodes() if n["NodeID"] == node), None)
        except RayError:  # it died before it said where it was
            return None

    def is_alive(self) -> bool:
        return not self._closed and not self._settle(0)

    @property
    def exitcode(self) -> int | None:
        return self._outcome["code"] if self._settle(0) else None

    @property
    def ended_at(self) -> float | None:
        """time.time() on the actor when the run ended (None while it runs or when it died)."""
        return self._outcome["ended_at"] if self._settle(0) else None

    @property
    def estop_at(self) -> float | None:
        return self._outcome.get("estop_at") if self._settle(0) else None

    def join(self, timeout: float | None = None) -> bool:
        return self._settle(timeout)

    def kill(self) -> None:
        if not self._settle(0):
            self._killed = True
            try:
                ray.kill(self.actor, no_restart=True)
            except (RayError, ValueError):  # already gone (the next settle says how)
                pass

    def where(self, timeout: float = 30.0) -> dict:
        """{"pid", "node_id", "actor_id"} of the actor (blocks: for tests and tools)."""
        return ray.get(self._where_ref, timeout=timeout)

    # --- messages
    def recv(self, timeout: float) -> dict[str, Any] | None:
        if self._buf:
            return self._buf.popleft()
        if self._eof:
            raise EOFError
        if self._pending is None:
            self._pending = self.actor.take.remote(self._seq, self.take_wait_s, self.batch)
        ready, _ = ray.wait([self._pending], timeout=timeout)
        if not ready:
            return None
        ref, self._pending = self._pending, None
        try:
            msgs, eof = ray.get(ref)
        except ActorUnavailableError:  # unreachable for now: the next take asks for the same again
            return None
        except RayActorError as exc:  # dead: what it sent before is all there is
            self._eof = True
            if not self._settle(2.0):
                self._died(exc)
            raise EOFError from None
        fresh = [m for seq, m in msgs if seq > self._seq]
        if msgs:
            self._seq = max(self._seq, msgs[-1][0])
        self._buf.extend(fresh)
        self._eof = eof
        if self._buf:
            return self._buf.popleft()
        if eof:
            raise EOFError
        return None

    def close(self) -> None:
        """Stop the run if it still goes (5 s to end), then end the actor (frees its CPU)."""
        if self._closed:
            return
        if not self._settle(0):
            self.estop()
            self._settle(5.0)
        try:
            ray.kill(self.actor, no_restart=True)
        except (RayError, ValueError):
            pass
        self._closed = True


def death_words(exc: BaseException, node_alive: bool | None) -> str:
    """Why an actor's run ended without its result, in our words, then Ray's. Ray words one
    death several ways (a node's: "its node has died", or an RPC reset while the cluster had not
    yet noticed), so the cluster's view of the node decides where it is known."""
    ray_says = _one_line(exc)
    text = ray_says.lower()
    if node_alive is False or isinstance(exc, NodeDiedError) or "node has died" in text:
        cause = "its node is gone"
    elif "ray.kill" in text:
        cause = "it was killed (ray.kill)"
    elif node_alive is True or "worker process has died" in text:
        cause = "its worker process died"
    else:
        cause = "it ended without its result"
    return f"Ray actor died: {cause} (Ray: {ray_says})"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return (f"{type(exc).__name__}: {text}" if text else type(exc).__name__)[:500]


class RayExecutor:
    """Each run as a Ray actor with one CPU, on the cluster `address` names (None: RAY_ADDRESS,
    else a local Ray started here). Ray is initialised on the first start, not before (the
    server's start does not wait for a cluster). `actor_options`: Ray's `.options(...)` for
    every run actor, e.g. {"resources": {"go2w": 1}} to run on the node wired to the robot."""

    def __init__(self, address: str | None = None, num_cpus: float = 1.0, orphan_s: float = ORPHAN_S,
                 init_kwargs: dict | None = None, actor_options: dict | None = None):
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.num_cpus, self.orphan_s = num_cpus, orphan_s
        self.init_kwargs = init_kwargs or {}
        self.actor_options = actor_options or {}
        self._cls = None
        self._lock = threading.Lock()

    def _actor_class(self):
        with self._lock:
            if not ray.is_initialized():
                ray.init(address=self.address, **self.init_kwargs)
            if self._cls is None:
                # Never restarted or retried: a restarted actor would drive the run again from
                # its start, beside the laps already stored; a death fails the run instead.
                self._cls = ray.remote(num_cpus=self.num_cpus, max_concurrency=6, max_restarts=0,
                                       max_task_retries=0)(RunActor)
            return self._cls

    def start(self, spec: RunSpec) -> RayRunHandle:
        cls = self._actor_class()
        actor = (cls.options(**self.actor_options) if self.actor_options else cls).remote(spec, self.orphan_s)
        return RayRunHandle(spec.run_id, actor)

