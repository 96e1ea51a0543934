"""A study spec (TOML): what to run, checked in full before anything runs.

    name = "vmax-roll"                  # the study's identity: the same name resumes it
    track = "tracks/l_track.json"       # relative to the spec file
    plants = ["bicycle"]
    roll = ["on", "off"]
    laps = 1
    seeds = [0, 1]                      # or {count = 4}: seeds 0..3
    samples = 8                         # Monte-Carlo draws of the range axes (needed with one)
    mc_seed = 0                         # the draws' generator seed

    [params]                            # fixed overrides for every run (as a --params file)
    plant.latency_s = 0.02

    [axes]                              # dotted paths into controller.params.Params
    "mpc.bounds.v_max" = [2.5, 3.0]                  # grid: every value
    "plant.latency_s" = {low = 0.0, high = 0.05}     # range: `samples` uniform draws

Grid axes, plants, roll and seeds are crossed; the range axes are drawn jointly, `samples`
times, and crossed with the rest. Every axis value and every point's parameters go through
controller.params' own rules (`with_overrides`, `check_run_params`), so a bad spec is one
StudyError line, never a half-run study.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from controller.params import Params, ParamsError, with_overrides
from controller.registry import REALTIME_ONLY, check_plant_options
from controller.run_build import build_run_params
from controller.run_inputs import check_int, parse_on_off

KEYS = ("name", "track", "plants", "roll", "laps", "seeds", "samples", "mc_seed", "params", "axes", "description")
MAX_POINTS = 100_000  # a typo in a grid should not queue a million runs


class StudyError(ValueError):
    """A spec that cannot run; the message is one line for the user."""


@dataclass(frozen=True)
class Axis:
    path: str  # "mpc.bounds.v_max"
    values: tuple[float, ...] = ()  # grid
    low: float | None = None  # range
    high: float | None = None

    @property
    def is_range(self) -> bool:
        return self.low is not None


@dataclass(frozen=True)
class StudySpec:
    name: str
    track: Path
    plants: tuple[str, ...]
    roll: tuple[bool, ...]
    laps: int
    seeds: tuple[int, ...]
    axes: tuple[Axis, ...]
    params: dict[str, Any]
    samples: int = 0
    mc_seed: int = 0
    description: str = ""

    def as_dict(self) -> dict[str, Any]:
        """The spec as recorded with the study (what makes a rerun the same study)."""
        return {"name": self.name, "track": str(self.track), "plants": list(self.plants),
                "roll": list(self.roll), "laps": self.laps, "seeds": list(self.seeds),
                "samples": self.samples, "mc_seed": self.mc_seed, "params": self.params,
                "axes": {a.path: ({"low": a.low, "high": a.high} if a.is_range else list(a.values))
                         for a in self.axes}}


def nested(path: str, value: Any) -> dict[str, Any]:
    """{"a": {"b": value}} of "a.b": the shape with_overrides takes."""
    out: Any = value
    for part in reversed(path.split(".")):
        out = {part: out}
    return out


def merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise StudyError(f"{where} must be a finite number, got {value!r}")
    return value


def _list(value: Any, where: str) -> list:
    items = value if isinstance(value, list) else [value]
    if not items:
        raise StudyError(f"{where} must not be empty")
    return items


def _check_override(base: Params, path: str, value: Any) -> None:
    if not path or any(not part for part in path.split(".")):
        raise StudyError(f"axis '{path}' is not a dotted parameter path (e.g. mpc.bounds.v_max)")
    try:
        with_overrides(base, nested(path, value))
    except ParamsError as exc:
        raise StudyError(f"axis '{path}': {exc}") from None


def _axis(path: str, raw: Any, base: Params) -> Axis:
    where = f"axis '{path}'"
    if isinstance(raw, dict):
        unknown = set(raw) - {"low", "high"}
        if unknown or not {"low", "high"} <= set(raw):
            raise StudyError(f"{where}: a range is {{low = ..., high = ...}}, got keys {sorted(raw)}")
        low, high = _number(raw["low"], f"{where} low"), _number(raw["high"], f"{where} high")
        if not low < high:
            raise StudyError(f"{where}: low ({low}) must be below high ({high})")
        for v in (low, high):
            _check_override(base, path, v)
        return Axis(path, low=float(low), high=float(high))
    values = _list(raw, where)
    for v in values:
        _check_override(base, path, v)
    if len(set(map(repr, values))) != len(values):
        raise StudyError(f"{where}: repeated values {values}")
    return Axis(path, values=tuple(values))


def _seeds(raw: Any) -> tuple[int, ...]:
    if isinstance(raw, dict):
        if set(raw) != {"count"}:
            raise StudyError(f"seeds is a list of integers or {{count = N}}, got keys {sorted(raw)}")
        n = raw["count"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise StudyError(f"seeds.count must be a positive integer, got {n!r}")
        if n > MAX_POINTS:  # refused before the seeds are listed (10**18 of them fill no memory)
            raise StudyError(f"seeds.count {n} makes more than {MAX_POINTS} runs")
        return tuple(range(n))
    seeds = _list(raw, "seeds")
    try:
        out = tuple(check_int(s, "seed") for s in seeds)
    except ParamsError as exc:
        raise StudyError(str(exc)) from None
    if len(set(out)) != len(out):
        raise StudyError(f"seeds repeat: {list(out)}")
    return out


def parse_spec(data: dict[str, Any], base_dir: Path = Path(".")) -> StudySpec:
    """A checked StudySpec of a parsed TOML table; StudyError (one line) otherwise."""
    unknown = sorted(set(data) - set(KEYS))
    if unknown:
        raise StudyError(f"unknown key(s) {', '.join(unknown)} (known: {', '.join(KEYS)})")
    for key in ("name", "track"):
        if not isinstance(data.get(key), str) or not data[key].strip():
            raise StudyError(f"'{key}' must be a non-empty string")
    name = data["name"].strip()
    if len(name) > 200:
        raise StudyError("name must be at most 200 characters")
    track = Path(data["track"])
    track = track if track.is_absolute() else (base_dir / track)
    if not track.is_file():
        raise StudyError(f"track file not found: {track}")
    plants = tuple(_list(data.get("plants", ["bicycle"]), "plants"))
    try:
        for p in plants:
            if not isinstance(p, str):
                raise ParamsError(f"plants must be names, got {p!r}")
            check_plant_options(p)
            if p in REALTIME_ONLY:
                raise ParamsError(f"studies run on simulated time; the {p} plant is the robot itself")
        roll = tuple(dict.fromkeys(parse_on_off(r, "roll") for r in _list(data.get("roll", ["on", "off"]), "roll")))
        laps = check_int(data.get("laps", 1), "laps")
        overrides = data.get("params", {})
        if not isinstance(overrides, dict):
            raise ParamsError("[params] must be a table of parameter overrides")
        base = with_overrides(Params(), overrides)
    except ParamsError as exc:
        raise StudyError(str(exc)) from None
    axes_raw = data.get("axes", {})
    if not isinstance(axes_raw, dict):
        raise StudyError("[axes] must be a table: \"dotted.path\" = [values] or {low, high}")
    axes = tuple(_axis(path, raw, base) for path, raw in axes_raw.items())
    samples = data.get("samples", 0)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 0:
        raise StudyError(f"samples must be a non-negative integer, got {samples!r}")
    if any(a.is_range for a in axes) and samples < 1:
        raise StudyError("range axes need samples = N (how many Monte-Carlo draws)")
    if samples and not any(a.is_range for a in axes):
        raise StudyError("samples is set but no axis is a range {low, high}")
    mc_seed = data.get("mc_seed", 0)
    if isinstance(mc_seed, bool) or not isinstance(mc_seed, int) or mc_seed < 0:
        raise StudyError(f"mc_seed must be a non-negative integer, got {mc_seed!r}")
    spec = StudySpec(name=name, track=track, plants=plants, roll=roll, laps=laps, seeds=_seeds(data.get("seeds", [0])),
                     axes=axes, params=overrides, samples=samples, mc_seed=mc_seed,
                     description=str(data.get("description", "")))
    n = len(plants) * len(roll) * len(spec.seeds) * max(1, samples) * math.prod(len(a.values) or 1 for a in axes)
    if n > MAX_POINTS:
        raise StudyError(f"the spec makes {n} runs, more than {MAX_POINTS}")
    return spec


def load_spec(path: str | Path) -> StudySpec:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise StudyError(f"study spec not found: {path}") from None
    except IsADirectoryError:
        raise StudyError(f"study spec is a directory: {path}") from None
    except OSError as exc:
        raise StudyError(f"cannot read study spec {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise StudyError(f"study spec {path} is not valid TOML: {exc}") from None
    return parse_spec(data, path.resolve().parent)


def point_params(spec: StudySpec, values: dict[str, Any]) -> Params:
    """The Params of one point (spec overrides, then the axes' values), by the run rules."""
    overrides = spec.params
    for path, v in values.items():
        overrides = merge(overrides, nested(path, v))
    try:
        return build_run_params(overrides=overrides)
    except ParamsError as exc:
        shown = ", ".join(f"{k}={v!r}" for k, v in values.items())
        raise StudyError(f"point {shown or '(no axes)'}: {exc}") from None
