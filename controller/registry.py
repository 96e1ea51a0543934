"""Plants by name: the one place that maps a name to a plant (the simulators in controller.plants, the robot in controller.link)."""

from __future__ import annotations

import os

from controller.params import CHOICES, Params, ParamsError

PLANTS = ("bicycle", "fourwheel", "mujoco", "go2w")  # go2w: the real robot over DDS
REALTIME_ONLY = ("go2w",)  # plants that run on the wall clock only (the loop checks it too)
ROBOT_MODEL_PLANTS = ("mujoco", "go2w")  # take an MJCF (robot_model): the simulated and the real Go2-W
ROLL_MODEL_PLANTS = ("bicycle",)  # take a roll model (plant.roll_model's words)


def check_plant_options(name: str, roll_model: str | None = None, robot_model: str | None = None) -> None:
    """Raise ParamsError unless plant `name` exists and takes the options given."""
    if name not in PLANTS:
        raise ParamsError(f"unknown plant {name!r} (available: {', '.join(PLANTS)})")
    if robot_model is not None:
        if name not in ROBOT_MODEL_PLANTS:
            raise ParamsError(f"robot_model applies to the {' and '.join(ROBOT_MODEL_PLANTS)} plants, not to {name!r}")
        if not os.path.isfile(str(robot_model)):
            raise ParamsError(f"robot model not found: {robot_model}")
    if roll_model is not None:
        if name not in ROLL_MODEL_PLANTS:
            raise ParamsError(f"roll_model applies to the {' and '.join(ROLL_MODEL_PLANTS)} plant, not to {name!r}")
        allowed = CHOICES["plant.roll_model"]
        if roll_model not in allowed:
            raise ParamsError(f"unknown roll model {roll_model!r} (use one of {', '.join(allowed)})")


def make_plant(name: str, params: Params, seed: int = 0, roll_model: str | None = None,
               robot_model: str | None = None):
    """A fresh plant. roll_model: bicycle only; robot_model: an MJCF path, mujoco and go2w only.

    Raises ParamsError (a ValueError) for a plant or option that does not fit."""
    check_plant_options(name, roll_model, robot_model)
    if name == "bicycle":
        from controller.plants.bicycle import BicyclePlant

        return BicyclePlant(params, roll_model=roll_model, seed=seed)
    if name == "fourwheel":
        from controller.plants.fourwheel import FourWheelPlant

        return FourWheelPlant(params, seed=seed)
    if name == "mujoco":
        from controller.plants.mujoco_go2w import MujocoGo2WPlant

        return MujocoGo2WPlant(params, model_path=robot_model, seed=seed)
    if name == "go2w":
        from controller.link.plant import Go2WDDSPlant

        return Go2WDDSPlant(params, model_path=robot_model, seed=seed)
    raise AssertionError(f"plant {name!r} is in PLANTS but has no constructor here")
