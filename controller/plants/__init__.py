"""Plants the loop can drive. `make_plant` is the one place that maps a name to a plant."""

from __future__ import annotations

from controller.params import Params

PLANTS = ("bicycle", "fourwheel", "mujoco", "go2w")  # go2w: the real robot over DDS
REALTIME_ONLY = ("go2w",)  # plants that run on the wall clock only (the loop checks it too)


def make_plant(name: str, params: Params, seed: int = 0, roll_model: str | None = None,
               robot_model: str | None = None):
    """A fresh plant. roll_model: bicycle only; robot_model: an MJCF path, mujoco and go2w only."""
    if robot_model is not None and name not in ("mujoco", "go2w"):
        raise ValueError(f"--robot-model applies to the mujoco and go2w plants, not to {name!r}")
    if roll_model is not None and name != "bicycle":
        raise ValueError(f"--roll-model applies to the bicycle plant, not to {name!r}")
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
        from controller.plants.go2w_dds import Go2WDDSPlant

        return Go2WDDSPlant(params, model_path=robot_model, seed=seed)
    raise ValueError(f"unknown plant {name!r} (available: {', '.join(PLANTS)})")
