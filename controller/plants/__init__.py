"""Plants the loop can drive. `make_plant` is the one place that maps a name to a plant."""

from __future__ import annotations

from controller.params import Params

PLANTS = ("bicycle",)


def make_plant(name: str, params: Params, seed: int = 0, roll_model: str | None = None):
    if name == "bicycle":
        from controller.plants.bicycle import BicyclePlant

        return BicyclePlant(params, roll_model=roll_model, seed=seed)
    raise ValueError(f"unknown plant {name!r} (available: {', '.join(PLANTS)})")
