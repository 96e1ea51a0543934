"""A study's points: the spec expanded into runs, each with a stable key.

The key is what makes a study resumable and its writes idempotent: the same spec expands to
the same points with the same keys on every machine and every rerun (the Monte-Carlo draws
come from `mc_seed`), and the database holds at most one run per (study, key).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from controller.params import ParamsError, to_dict
from controller.registry import check_plant_params
from controller.study.seeds import check_seeds_vary
from controller.study.spec import StudyError, StudySpec, point_params


@dataclass(frozen=True)
class Point:
    index: int
    plant: str
    roll: bool
    seed: int
    values: tuple[tuple[str, Any], ...]  # (axis path, value), in the spec's axis order
    params: dict[str, Any]  # controller.params.to_dict of the point's Params

    @property
    def coords(self) -> dict[str, Any]:
        return {"plant": self.plant, "roll": self.roll, "seed": self.seed, **dict(self.values)}

    @property
    def key(self) -> str:
        """sha1 of the canonical coordinates: 40 characters whatever the number of axes."""
        text = json.dumps(self.coords, sort_keys=True, separators=(",", ":"))
        return hashlib.sha1(text.encode()).hexdigest()

    @property
    def v_max(self) -> float:
        return float(self.params["mpc"]["bounds"]["v_max"])

    def label(self) -> str:
        parts = [self.plant, f"roll {'ON' if self.roll else 'OFF'}", f"seed {self.seed}"]
        parts += [f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in self.values]
        return ", ".join(parts)


def draws(spec: StudySpec) -> list[dict[str, float]]:
    """The Monte-Carlo draws of the range axes (uniform in [low, high]), one dict per sample."""
    ranges = [a for a in spec.axes if a.is_range]
    if not ranges:
        return [{}]
    rng = np.random.default_rng(spec.mc_seed)
    u = rng.random((spec.samples, len(ranges)))
    # rounded so a key read back from JSON or a database column is the same float
    return [{a.path: round(float(a.low + (a.high - a.low) * u[i, j]), 12) for j, a in enumerate(ranges)}
            for i in range(spec.samples)]


def expand(spec: StudySpec) -> list[Point]:
    """Every point of the study, each checked (its parameters, the low level on its plant), and
    seeds that vary something (controller.study.seeds)."""
    grids = [a for a in spec.axes if not a.is_range]
    order = [a.path for a in spec.axes]
    points: list[Point] = []
    combos = itertools.product(spec.plants, spec.roll, itertools.product(*(a.values for a in grids)), draws(spec),
                               spec.seeds)
    for plant, roll, grid, draw, seed in combos:
        values = {**{a.path: v for a, v in zip(grids, grid)}, **draw}
        p = point_params(spec, values)
        try:
            check_plant_params(plant, p)
        except ParamsError as exc:
            raise StudyError(f"plant {plant}: {exc}") from None
        points.append(Point(len(points), plant, roll, seed, tuple((k, values[k]) for k in order), to_dict(p)))
    if len({pt.key for pt in points}) != len(points):  # grid values equal once coerced, e.g. 3 and 3.0
        raise StudyError("two points of the spec are the same run (repeated axis values?)")
    check_seeds_vary(spec.seeds, spec.plants, points)
    return points


def axis_value(params: dict[str, Any], path: str) -> Any:
    """The value at a dotted path of a recorded params dict (None where it is absent)."""
    node: Any = params
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node
