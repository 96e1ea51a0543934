"""The joint-level plants' low level, chosen by params.lowlevel.kind: the model-based
controller ("model") or the paper's RL policy ("policy", params.lowlevel.policy)."""

from __future__ import annotations

from controller.lowlevel.model_based import ModelBasedLowLevel
from controller.lowlevel.policy import PolicyLowLevel
from controller.params import CHOICES, Params, ParamsError
from controller.robot.legs import LegGeometry

LowLevel = ModelBasedLowLevel | PolicyLowLevel


def make_lowlevel(params: Params, geometry: LegGeometry, tau_max=None) -> LowLevel:
    kind = params.lowlevel.kind
    if kind == "model":
        return ModelBasedLowLevel(params, geometry, tau_max)
    if kind == "policy":
        return PolicyLowLevel(params, geometry, tau_max, params.lowlevel.policy)
    raise ParamsError(f"lowlevel.kind {kind!r}: use {' or '.join(CHOICES['lowlevel.kind'])}")
