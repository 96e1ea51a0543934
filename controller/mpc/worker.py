"""The MPC in a background thread, and the publisher's rule for which command to send.

The paper's experimental architecture: the MPC solves in a background thread while a 10 Hz
timer publishes the last valid solution, even if the newest solve is late or infeasible.
A `Plan` is a valid solution stamped with the time of the state it started from; the
publisher sends the plan's input for the current time, so after a failed solve it sends
u_{k+1|k-1}, then u_{k+2|k-2}, ... A failed or late solve is counted, never fatal.
A solver that raises is: the thread stops and every later wait() or latest() raises
SolverCrashed, so the loop ends the run instead of driving the last plan on.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from controller.mpc.solver import MPC, MPCSolution


@dataclass(frozen=True)
class Plan:
    t: float  # time of the state the solve started from
    U: np.ndarray  # (N, 3)
    Z: np.ndarray  # (N + 1, 8)
    solve_ms: float
    seq: int

    def command_at(self, t: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(u_{k+j|k}, z_{k+j+1|k}) for time t: the plan's input now and the state it leads to."""
        j = int(np.floor((t - self.t) / dt + 1e-9))
        j = min(max(j, 0), len(self.U) - 1)
        return self.U[j], self.Z[j + 1]

    def state_at(self, t: float, dt: float) -> np.ndarray:
        """The predicted state at time t, linear between the plan's nodes (held past its ends)."""
        s = min(max((t - self.t) / dt, 0.0), len(self.Z) - 1.0)
        j = min(int(np.floor(s)), len(self.Z) - 2)
        a = s - j
        return (1.0 - a) * self.Z[j] + a * self.Z[j + 1]


class SolverCrashed(RuntimeError):
    """The MPC thread died: its solve raised. The message is the reason, on one line."""


@dataclass
class SolveStats:
    solves: int = 0
    failures: int = 0
    deadline_misses: int = 0
    solve_ms: list[float] = field(default_factory=list)
    last_status: str = ""


@dataclass
class _Request:
    seq: int
    t: float
    z: np.ndarray
    ref: np.ndarray
    u_prev: np.ndarray


class MPCWorker:
    """Owns one MPC and its thread. submit() replaces any request not yet started."""

    def __init__(self, mpc: MPC, deadline_s: float):
        self.mpc = mpc
        self.deadline_s = deadline_s
        self.stats = SolveStats()
        self._cv = threading.Condition()
        self._pending: _Request | None = None
        self._latest: Plan | None = None
        self._last_done_seq = -1
        self._seq = 0
        self._closed = False
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="mpc-solver", daemon=True)
        self._thread.start()

    def submit(self, t: float, z: np.ndarray, ref: np.ndarray, u_prev: np.ndarray) -> int:
        with self._cv:
            self._seq += 1
            self._pending = _Request(self._seq, t, np.array(z), np.array(ref), np.array(u_prev))
            self._cv.notify_all()
            return self._seq

    def wait(self, seq: int, timeout: float | None = None) -> bool:
        """Block until request `seq` (or a later one) has been solved; False on timeout."""
        with self._cv:
            done = self._cv.wait_for(lambda: self._last_done_seq >= seq or self._closed, timeout)
            self._raise_if_crashed()
            return done

    def latest(self) -> Plan | None:
        """The newest valid plan; SolverCrashed once the thread has died (the realtime loop
        only ever calls this, so a dead solver must not look like a slow one)."""
        with self._cv:
            self._raise_if_crashed()
            return self._latest

    def _raise_if_crashed(self) -> None:
        if self._error is not None:
            exc = self._error
            first = (str(exc).strip().splitlines() or [""])[0]
            reason = f"{type(exc).__name__}: {first}" if first else type(exc).__name__
            raise SolverCrashed(f"MPC thread crashed: {reason}") from exc

    def close(self) -> None:
        with self._cv:
            self._closed = True
            self._cv.notify_all()
        self._thread.join(timeout=5.0)

    def __enter__(self) -> "MPCWorker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._pending is not None or self._closed)
                if self._closed:
                    return
                req, self._pending = self._pending, None
            try:
                sol: MPCSolution = self.mpc.solve(req.z, req.ref, req.u_prev)
            except Exception as exc:  # a solver bug must not hang the loop waiting on us
                with self._cv:
                    self._error = exc
                    self._closed = True
                    self._cv.notify_all()
                return
            with self._cv:
                st = self.stats
                st.solves += 1
                st.solve_ms.append(sol.solve_ms)
                st.last_status = sol.status
                late = sol.solve_ms > 1e3 * self.deadline_s
                if late:
                    st.deadline_misses += 1
                if not sol.ok:
                    st.failures += 1
                else:
                    # A late plan is still the newest valid one: it is published from now on.
                    self._latest = Plan(req.t, sol.U.copy(), sol.Z.copy(), sol.solve_ms, req.seq)
                self._last_done_seq = req.seq
                self._cv.notify_all()
