"""Plants by name: the one place that maps a name to a plant (the simulators in controller.plants, the robot in controller.link),
and that says which plants take which low level (params.lowlevel)."""

from __future__ import annotations

import os

from typing import Any

from controller.params import CHOICES, LowLevelParams, Params, ParamsError

PLANTS = ("bicycle", "fourwheel", "mujoco", "go2w")  # go2w: the real robot over DDS
REALTIME_ONLY = ("go2w",)  # plants that run on the wall clock only (the loop checks it too)
ROBOT_MODEL_PLANTS = ("mujoco", "go2w")  # take an MJCF (robot_model): the simulated and the real Go2-W
ROLL_MODEL_PLANTS = ("bicycle",)  # take a roll model (plant.roll_model's words)
# Joint-level plants: the MPC's u goes through a 50 Hz low level to 16 joint targets, the
# model-based one or a policy (params.lowlevel). The bicycle and four-wheel plants realise u
# themselves, so a policy there would be silently ignored.
LOWLEVEL_PLANTS = ("mujoco", "go2w")
# What a run's seed draws from, by plant: every pose the MPC gets passes through the loop's
# motion-capture noise (controller.loop.RunLoop.sense); only the bicycle also perturbs the command
# it delivers (controller.plants.bicycle). The four-wheel and MuJoCo plants are deterministic, so
# where all of a plant's are 0 every seed drives the same run (tests/test_study_seeds.py).
SEEDED_PARAMS = {"bicycle": ("plant.noise_std", "plant.mocap_noise_std"), "fourwheel": ("plant.mocap_noise_std",),
                 "mujoco": ("plant.mocap_noise_std",), "go2w": ("plant.mocap_noise_std",)}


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


def check_plant_params(name: str, params: Params) -> str | None:
    """The parameters that must fit the plant, checked before a run starts: the low level
    (check_lowlevel: the policy file it drives with, returned), the motion-capture source
    (check_mocap) and the on-board split (go2w only). ParamsError, one line."""
    if params.dds.onboard and name != "go2w":
        raise ParamsError(f"dds.onboard (the low level on the robot) applies to the go2w plant, not to {name!r}")
    check_mocap(name, params)
    return check_lowlevel(name, params)


def check_mocap(name: str, params: Params) -> None:
    """dds.mocap: a source the go2w plant can open (controller.link.mocap_spec's words); the
    simulated plants measure their own pose, so anything but the default there is refused."""
    if params.dds.mocap == "dds":
        return
    if name != "go2w":
        raise ParamsError(f"dds.mocap ({params.dds.mocap!r}) applies to the go2w plant (the robot), not to {name!r}")
    from controller.link.mocap_spec import MocapSpecError, parse_mocap

    try:
        parse_mocap(params.dds.mocap)
    except MocapSpecError as exc:
        raise ParamsError(f"dds.mocap: {exc}") from None


def check_lowlevel(name: str, params: Params) -> str | None:
    """The policy file a run on plant `name` drives with (None: the model-based low level).

    ParamsError, one line, for a policy on a plant without joints, a policy that is neither a
    shipped name nor a file, or a file that does not load (controller.policy.files's words)."""
    lowlevel = params.lowlevel
    if lowlevel.kind != "policy":
        return None
    if name not in LOWLEVEL_PLANTS:
        raise ParamsError(f"lowlevel.kind 'policy' applies to the {' and '.join(LOWLEVEL_PLANTS)} plants "
                          f"(joint level), not to {name!r}")
    policy_file = _policy_file()
    path = policy_file.resolve_policy(lowlevel.policy)  # "" = the default shipped policy
    try:
        policy_file.check_policy_file(path)
    except ImportError as exc:  # the file's runtime (onnxruntime for .onnx, torch for .pt) is missing
        raise ParamsError(f"{path}: its runtime is not installed here ({exc})") from None
    return str(path)


def _policy_file():
    # Imported only for a policy run: a machine without the policy runtime (onnxruntime,
    # torch) still runs the model-based low level.
    try:
        from controller.policy import files as policy_file
    except ImportError as exc:
        raise ParamsError(f"the policy low level is not available here: {exc}") from None
    return policy_file


def lowlevel_choices() -> dict[str, Any]:
    """What a run may choose as its low level, for GET /api/limits and the UIs' selects:
    the kinds, the default, the plants that take one, and the shipped policies' names."""
    try:
        policy_file = _policy_file()
        policies, default_policy = list(policy_file.available_policies()), policy_file.DEFAULT_POLICY
    except ParamsError:  # no policy runtime: no policy to offer
        policies, default_policy = [], None
    return {"lowlevel": {"choices": list(CHOICES["lowlevel.kind"]), "default": LowLevelParams().kind,
                         "plants": list(LOWLEVEL_PLANTS), "default_policy": default_policy},
            "policies": policies}


def make_plant(name: str, params: Params, seed: int = 0, roll_model: str | None = None,
               robot_model: str | None = None):
    """A fresh plant. roll_model: bicycle only; robot_model: an MJCF path, mujoco and go2w only.

    Raises ParamsError (a ValueError) for a plant, option or low level that does not fit."""
    check_plant_options(name, roll_model, robot_model)
    check_plant_params(name, params)
    if name == "bicycle":
        from controller.plants.bicycle import BicyclePlant

        return BicyclePlant(params, roll_model=roll_model, seed=seed)
    if name == "fourwheel":
        from controller.plants.fourwheel import FourWheelPlant

        return FourWheelPlant(params, seed=seed)
    if name == "mujoco":
        from controller.plants.mujoco_go2w import MujocoGo2WPlant

        return MujocoGo2WPlant(params, model_path=robot_model, seed=seed)
    if name == "go2w" and params.dds.onboard:  # the paper's split: the low level on the robot
        from controller.onboard.workstation import Go2WOnboardPlant

        return Go2WOnboardPlant(params, model_path=robot_model, seed=seed)
    if name == "go2w":
        from controller.link.plant import Go2WDDSPlant

        return Go2WDDSPlant(params, model_path=robot_model, seed=seed)
    raise AssertionError(f"plant {name!r} is in PLANTS but has no constructor here")
