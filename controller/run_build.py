"""A run's parameters, built one way for every entry: the CLI (`rollrace run`, `experiment`,
...), the run manager behind the API and the live view, the raceline jobs and the study points.

`build_run_params` takes what a run request may say (a parameter file or an override table,
v_max, the low level and its policy, the pose source and on-board split, the start and the
out-lap) and gives the checked `Params`: the parameters' own rules, the run's limits and safety
ranges (controller.run_inputs.check_run_params) and, given the plant, the low level, pose source
and on-board split against it with its policy file loaded (controller.registry.check_plant_params).
A refusal is one ParamsError line, the same words at every entry.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from controller.params import Params, ParamsError, load_params, with_overrides, with_v_max
from controller.registry import check_plant_params
from controller.run_inputs import check_run_params, with_link, with_lowlevel


def _with_laps(overrides: dict[str, Any] | None, start: str | None, out_lap: bool | None) -> dict[str, Any] | None:
    """The overrides with the start and out-lap choices in their `laps` table (the choices win)."""
    laps = {k: v for k, v in (("start", start), ("out_lap", out_lap)) if v is not None}
    if not laps:
        return overrides
    out = dict(overrides or {})
    table = out.get("laps")
    out["laps"] = {**table, **laps} if isinstance(table, dict) else laps
    return out


def build_run_params(*, params_file: str | Path | None = None, overrides: dict[str, Any] | None = None,
                     v_max: Any = None, lowlevel: str | None = None, policy: str | None = None,
                     onboard: bool | None = None, mocap: str | None = None, start: str | None = None,
                     out_lap: bool | None = None, plant: str | None = None) -> Params:
    """Defaults, then the parameter file, then the override table with the request's choices
    merged in (each choice wins over the same entry of the table; on board the low level is the
    policy unless the request chose one), then v_max; checked by the run rules, and against
    `plant` when one is given. None anywhere: not asked for."""
    if overrides is not None and not isinstance(overrides, dict):
        raise ParamsError(f"params must be an object of parameter overrides, got {type(overrides).__name__}")
    table = with_lowlevel(overrides, lowlevel, policy)
    table = with_link(table, onboard, mocap, lowlevel is not None or policy is not None)
    table = _with_laps(table, start, out_lap)
    p = load_params(params_file) if params_file is not None else Params()
    p = with_overrides(p, table)
    if v_max is not None:
        p = with_v_max(p, v_max)
    check_run_params(p)
    if plant is not None:
        check_plant_params(plant, p)
    return p
