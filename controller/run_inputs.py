"""What a run may be asked for: the limits of its inputs and the one parser of each.

Every entry (the CLI, the API, the dashboard, the live view, the jobs service) checks a run's
laps, seed, speed limit and roll switch here, and turns its low-level choice (--lowlevel and
--policy, the API's `lowlevel` and `policy`) into parameters here, so one input gets one rule
and one message; the
API serves `limits()` at GET /api/limits and the UIs take their ranges from it (or, in
Python, from `RUN_LIMITS`). The parameters' own rules (v_min < v_max, dt > 0, ...) live in
their dataclasses (controller.params); these are the extra limits of a run request.

Safety ranges (SAFETY_RANGES): the robot link's settings (`dds.*`), the firmware PD gains
(`model_based.*`) and the wheel speed limit a run may be given, each with its reason: the run
ranges of controller.params.limits' table, where every numeric parameter's physical range is.
The rule is the same for every entry (API, CLI `rollrace run`, jobs): a lab that needs a wider
value changes the range there, with its reason, not one run's parameters. Tests that build Params
directly (with_overrides) are not runs and may leave the ranges (a loaded test machine's link
time-outs). The robot link also clamps every command's gains to these ranges' upper ends
(controller.link.plant), and the Go2-W model's joint ranges and torque limits may only be
narrowed for a run (GO2W_FACTS).
"""

from __future__ import annotations

import math
from typing import Any

from controller.params import Params, ParamsError
from controller.params.limits import check_limits, run_ranges, table
from controller.params.sim import Go2WModelParams

# laps: a run is recorded lap by lap; 100 laps of the L-track is ~15 min simulated, beyond it
# a request is a typo. v_max: above v_min (the MPC's lower speed bound, checked by
# Bounds) and at most 6 m/s, over twice the Go2-W's wheel limit (30.1 rad/s x 0.086 m =
# 2.59 m/s), which leaves the simulated plants room for speed sweeps. seed: what numpy's
# generators and the store's BIGINT column both take.
RUN_LIMITS: dict[str, dict[str, Any]] = {
    "laps": {"min": 1, "max": 100, "step": 1, "default": 10},
    "v_max": {"min_exclusive": Params().mpc.bounds.v_min, "max": 6.0, "step": 0.1,
              "default": Params().mpc.bounds.v_max, "unit": "m/s"},
    "seed": {"min": 0, "max": 2**63 - 1, "step": 1, "default": 0},
}

# dotted parameter -> (lowest, highest, unit, why): the run ranges of controller.params.limits'
# table (one table for every range). Rates: LowState 500 Hz, mocap 100 Hz.
SAFETY_RANGES: dict[str, tuple[float, float, str, str]] = run_ranges()

# The Go2-W model's facts a run may only narrow: joint ranges (within the robot's) and torque
# limits (at most the robot's), so the robot link's joint clamps stay inside the real robot's.
GO2W_FACTS = ("hip_range", "front_thigh_range", "rear_thigh_range", "calf_range",
              "hip_torque_nm", "thigh_torque_nm", "calf_torque_nm", "wheel_torque_nm")

_ON = ("on", "true", "1", "yes")
_OFF = ("off", "false", "0", "no")


def ui_v_max_range() -> tuple[float, float, float]:
    """(lowest, highest, step) a v_max input field offers: the first step above v_min, since
    v_min itself is refused (the MPC needs v_min < v_max)."""
    lim = RUN_LIMITS["v_max"]
    step = lim["step"]
    lo = round((math.floor(lim["min_exclusive"] / step + 1e-9) + 1) * step, 6)
    return lo, lim["max"], step


def limits() -> dict[str, Any]:
    """The run-input limits as JSON (GET /api/limits), with the field range the UIs use."""
    out = {k: dict(v) for k, v in RUN_LIMITS.items()}
    out["v_max"]["ui_min"] = ui_v_max_range()[0]
    # The safety parameters' documented ranges, so a client can show them before it asks.
    out["safety"] = {name: {"min": lo, "max": hi, "unit": unit, "why": why}
                     for name, (lo, hi, unit, why) in SAFETY_RANGES.items()}
    # Every numeric parameter's unit and physical range, with its source.
    out["params"] = table()
    return out


def parse_on_off(value: Any, name: str = "roll") -> bool:
    """true/false, or the words on/off (true/false, yes/no, 1/0; any case)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, str):
        word = value.strip().lower()
        if word in _ON:
            return True
        if word in _OFF:
            return False
    raise ParamsError(f"{name} must be on or off (or true/false), got {value!r}")


def check_int(value: Any, name: str) -> int:
    """An integer run input inside RUN_LIMITS[name] (a float with no fraction counts, 3.0 = 3)."""
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if isinstance(value, bool) or not isinstance(value, int):
        raise ParamsError(f"{name} must be an integer, got {value!r}")
    lim = RUN_LIMITS[name]
    if not lim["min"] <= value <= lim["max"]:
        raise ParamsError(f"{name} must be between {lim['min']} and {lim['max']}, got {value}")
    return value


def lowlevel_override(lowlevel: str | None, policy: str | None) -> dict[str, str] | None:
    """A run's low-level choice as the `lowlevel` parameters' override (None: nothing chosen).

    A policy alone means the policy low level; the model-based one clears any policy a
    parameter file named, since a policy it does not run would be silently ignored (the
    parameters refuse one: controller.params.lowlevel.LowLevelParams)."""
    if lowlevel is None and policy is None:
        return None
    kind = "policy" if lowlevel is None else lowlevel
    out = {"kind": kind}
    if policy is not None:
        out["policy"] = policy
    elif kind == "model":
        out["policy"] = ""
    return out


def with_lowlevel(overrides: dict[str, Any] | None, lowlevel: str | None,
                  policy: str | None) -> dict[str, Any] | None:
    """A run request's parameter overrides with its low-level choice merged in (the choice wins
    over a `lowlevel` table in `overrides`); anything but a table is left for with_overrides
    to refuse with its own message."""
    choice = lowlevel_override(lowlevel, policy)
    if choice is None or not (overrides is None or isinstance(overrides, dict)):
        return overrides
    out = dict(overrides or {})
    table = out.get("lowlevel")
    out["lowlevel"] = {**table, **choice} if isinstance(table, dict) else choice
    return out


def with_link(overrides: dict[str, Any] | None, onboard: bool | None, mocap: str | None,
              lowlevel_chosen: bool) -> dict[str, Any] | None:
    """A run request's overrides with the robot link's choices merged in (`dds.onboard`,
    `dds.mocap`): on board, the low level is the paper's policy unless the request chose one.
    Anything but a table is left for with_overrides to refuse."""
    dds = {k: v for k, v in (("onboard", onboard), ("mocap", mocap)) if v is not None}
    if not dds or not (overrides is None or isinstance(overrides, dict)):
        return overrides
    out = dict(overrides or {})
    table = out.get("dds")
    out["dds"] = {**table, **dds} if isinstance(table, dict) else dds
    if onboard and not lowlevel_chosen and "lowlevel" not in out:
        out["lowlevel"] = {"kind": "policy"}
    return out


def _value(params: Params, dotted: str) -> Any:
    obj = params
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def check_safety(params: Params) -> Params:
    """`params` if every safety parameter is inside its SAFETY_RANGES range and the Go2-W's
    facts (GO2W_FACTS) are not widened; else ParamsError naming the parameter and its range."""
    for name, (lo, hi, unit, why) in SAFETY_RANGES.items():
        v = _value(params, name)
        if not lo <= v <= hi:  # NaN fails too
            u = f" {unit}" if unit else ""
            raise ParamsError(f"{name} ({v!r}) must be between {lo} and {hi}{u} for a run (safety range: {why})")
    robot = Go2WModelParams()
    for name in GO2W_FACTS:
        v, limit = getattr(params.go2w, name), getattr(robot, name)
        if isinstance(limit, tuple):
            if not (limit[0] <= v[0] and v[1] <= limit[1]):
                raise ParamsError(f"go2w.{name} ({v[0]!r}, {v[1]!r}) must lie within the robot's "
                                  f"({limit[0]}, {limit[1]}) rad for a run (a run may only narrow a joint range)")
        elif not v <= limit:
            raise ParamsError(f"go2w.{name} ({v!r}) must be at most the robot's {limit} N m for a run "
                              "(a run may only lower a torque limit)")
    return params


def check_run_params(params: Params) -> Params:
    """`params` if a run may use them: the dataclasses checked their own rules, this the run's
    (the speed limit, every number's physical range, the safety ranges)."""
    v_max, top = params.mpc.bounds.v_max, RUN_LIMITS["v_max"]["max"]
    if v_max > top:
        raise ParamsError(f"mpc.bounds.v_max ({v_max!r}) must be at most {top} m/s for a run")
    return check_safety(check_limits(params))
