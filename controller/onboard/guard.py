"""When the robot may move: the on-board side's guard, a pure state machine.

  idle --start--> running --plan older than plan_timeout_s--> braking --stopped--> latched
                     |   \\--estop--> latched (damping at once)
                     \\--end--> idle (the soft stop)
Braking: the speed target falls at the MPC's braking bound (|a_x_min|) from the speed when the
plan was lost, no yaw, no lean, through the model-based low level's wheel-speed loop (the
runner's choice: a policy tracks accelerations, it is no brake); once it reaches zero (or twice the time that takes, if the robot
does not slow down) the robot is damped. Latched: damping only, whatever arrives (a plan when
the link comes back included), until a new run starts: no surprise motion.
"""

from __future__ import annotations

from dataclasses import dataclass

IDLE, RUNNING, BRAKING, LATCHED = "idle", "running", "braking", "latched"


@dataclass(frozen=True)
class GuardState:
    mode: str = IDLE
    run_id: int = 0
    since: float = 0.0  # when the mode began [s, the on-board clock]
    v0: float = 0.0  # braking: the speed when it began [m/s]
    reason: str = ""


def on_start(run_id: int, now: float) -> GuardState:
    return GuardState(RUNNING, run_id, now)


def on_control(g: GuardState, run_id: int, kind: str, now: float) -> GuardState:
    """An "end" or "estop" for `run_id`: one for another run changes nothing, except an e-stop,
    which always stops whatever runs (stopping is always safe)."""
    if kind == "estop" and g.mode in (RUNNING, BRAKING, IDLE):
        return GuardState(LATCHED, g.run_id, now, reason="estop")
    if kind == "end" and run_id == g.run_id and g.mode in (RUNNING, BRAKING):
        return GuardState(IDLE, g.run_id, now, reason="ended")
    return g


def on_tick(g: GuardState, now: float, plan_age_s: float | None, v: float, timeout_s: float,
            brake_decel: float) -> GuardState:
    """The guard after one low-level tick: `plan_age_s` is the newest plan's age (None before
    the first plan: the robot holds its stance and the timeout runs from the run's start)."""
    if g.mode == RUNNING:
        age = now - g.since if plan_age_s is None else plan_age_s
        if age > timeout_s:
            return GuardState(BRAKING, g.run_id, now, v0=max(0.0, v), reason="plan_timeout")
    elif g.mode == BRAKING:
        t_stop = g.v0 / brake_decel
        if now - g.since >= t_stop and (abs(v) < 0.05 or now - g.since >= 2 * t_stop + 0.2):
            return GuardState(LATCHED, g.run_id, now, reason=g.reason)
    return g


def brake_speed(g: GuardState, now: float, brake_decel: float) -> float:
    """Braking: the speed target now."""
    return max(0.0, g.v0 - brake_decel * (now - g.since))
