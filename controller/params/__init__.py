"""The parameters as frozen, typed objects: the one source of truth.

The paper's tables are in `paper`, the plants' and the robot's settings in `sim`, the low
level's in `lowlevel`, the raceline's and the laps' in `race`, the rules in `rules`; this module composes them into `Params` and applies overrides.

Every number of the paper's appendix tables lives in `paper` exactly once. A run may override any
field from a TOML or JSON file (nested tables named like the dataclass fields); unknown keys
are an error so a typo never silently falls back to a default. `to_dict` gives what a run
records.
"""


from __future__ import annotations

import dataclasses
import json
import tomllib
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any

from controller.params.paper import (  # noqa: F401 - the tables, importable from controller.params
    VehicleParams,
    Bounds,
    SoftThresholds,
    StageWeights,
    InputWeights,
    RateWeights,
    ModelScheme,
    SolverParams,
    MPCParams,
    Rates,
    DeliveryGains,
    PolicyNetwork,
    ObservationNoise,
    RewardWeights,
    Randomization,
    RLParams,
)
from controller.params.coerce import coerce, field_hints
from controller.params.rules import CHOICES, ParamsError, RuleError  # noqa: F401
from controller.params.limits import check_limits
from controller.params.sim import (  # noqa: F401
    SuspensionParams,
    PlantParams,
    FourWheelParams,
    Go2WModelParams,
    MujocoParams,
    DDSParams,
)
from controller.params.lowlevel import LowLevelParams, ModelBasedParams  # noqa: F401
from controller.params.race import LapParams, RacelineParams  # noqa: F401


@dataclass(frozen=True)
class Params:
    vehicle: VehicleParams = field(default_factory=VehicleParams)
    mpc: MPCParams = field(default_factory=MPCParams)
    rates: Rates = field(default_factory=Rates)
    delivery: DeliveryGains = field(default_factory=DeliveryGains)
    plant: PlantParams = field(default_factory=PlantParams)
    fourwheel: FourWheelParams = field(default_factory=FourWheelParams)
    go2w: Go2WModelParams = field(default_factory=Go2WModelParams)
    mujoco: MujocoParams = field(default_factory=MujocoParams)
    model_based: ModelBasedParams = field(default_factory=ModelBasedParams)
    lowlevel: LowLevelParams = field(default_factory=LowLevelParams)
    dds: DDSParams = field(default_factory=DDSParams)
    raceline: RacelineParams = field(default_factory=RacelineParams)
    laps: LapParams = field(default_factory=LapParams)
    rl: RLParams = field(default_factory=RLParams)


def to_dict(obj: Any) -> dict[str, Any]:
    """Nested plain dict (JSON/TOML-ready) of a params object."""
    out = dataclasses.asdict(obj)
    return json.loads(json.dumps(out))  # tuples -> lists, plain floats


def _apply(obj: Any, overrides: dict[str, Any], where: str) -> Any:
    if not isinstance(overrides, dict):
        raise ParamsError(f"{where or 'params'}: expected a table, got {type(overrides).__name__}")
    known = {f.name: f for f in fields(obj)}
    changes: dict[str, Any] = {}
    for key, value in overrides.items():
        if key not in known:
            raise ParamsError(f"unknown parameter '{where + key}' (known: {', '.join(known)})")
        current = getattr(obj, key)
        name = where + key
        if is_dataclass(current):
            changes[key] = _apply(current, value, name + ".")
        else:
            changes[key] = coerce(field_hints(type(obj))[key], value, name)
    try:
        return replace(obj, **changes)
    except RuleError as exc:
        raise ParamsError(exc.template.replace("{at}", where)) from None


def with_overrides(params: Params, overrides: dict[str, Any] | None) -> Params:
    """A copy of `params` with the nested `overrides` applied (validated: the dataclasses' rules,
    then every number's physical range, controller.params.limits)."""
    if not overrides:
        return params
    return check_limits(_apply(params, overrides, ""))


def read_overrides(path: str | Path) -> dict[str, Any]:
    """The override table of a TOML/JSON parameter file, as written (not yet validated)."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ParamsError(f"cannot read parameter file {p}: {exc.strerror}") from None
    try:
        return json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ParamsError(f"parameter file {p} is not valid {p.suffix[1:] or 'TOML'}: {exc}") from None


def load_params(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> Params:
    """Defaults, then the TOML/JSON file at `path`, then `overrides`."""
    params = Params()
    if path is not None:
        params = with_overrides(params, read_overrides(path))
    return with_overrides(params, overrides)


def dump_params(params: Params, path: str | Path) -> None:
    p = Path(path)
    data = to_dict(params)
    if p.suffix == ".json":
        p.write_text(json.dumps(data, indent=2))
    else:
        import tomli_w

        p.write_text(tomli_w.dumps(data))


def with_v_max(params: Params, v_max: Any) -> Params:
    """`params` with the speed limit mpc.bounds.v_max set: the one override every entry offers."""
    return with_overrides(params, {"mpc": {"bounds": {"v_max": v_max}}})
