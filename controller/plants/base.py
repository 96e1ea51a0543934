"""What every plant takes and gives: the low level's command in, state and telemetry out."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from controller.lowlevel.command import LowLevelCommand


class PlantError(RuntimeError):
    """A plant that cannot go on (the robot link is down, ...); the message says why in one line."""


@dataclass
class PlantEvent:
    t: float
    kind: str  # "lift_off" | "rollover" | ...
    detail: str = ""


@dataclass
class PlantTelemetry:
    a_y: float
    ltr: float
    wheel_loads: tuple[float, float, float, float] | None = None  # FR, FL, RR, RL [N]
    extra: dict = field(default_factory=dict)


class LowLevel(Protocol):
    """Runs at the policy rate: turns the body-level command into what the plant executes."""

    def update(self, command: LowLevelCommand, plant: "Plant"): ...


class Plant(Protocol):
    name: str

    def make_lowlevel(self, params) -> LowLevel:
        """The low level this plant is driven through (body-level plants: pass-through)."""
        ...

    def reset(self, z0: np.ndarray) -> None: ...

    def step(self, target, dt: float) -> None:
        """Advance dt under the low level's latest output (a LowLevelCommand or joint targets)."""
        ...

    @property
    def t(self) -> float: ...

    @property
    def state(self) -> np.ndarray:
        """z = [x, y, psi, psi_dot, theta, theta_dot, v, beta] as motion capture would give it."""
        ...

    def telemetry(self) -> PlantTelemetry: ...

    def pop_events(self) -> list[PlantEvent]: ...

    @property
    def rolled_over(self) -> bool: ...

    # Optional, for plants that are a real robot (go2w):
    #   realtime_only = True   -> the loop refuses the lockstep clock;
    #   standing_start = True  -> the run starts from the measured state, not a flying start;
    #   end_run()              -> called once when the loop stops, whatever the reason (soft stop).


class LiftOffWatch:
    """Wheel lift-off events of a legged robot's four tires (FR, FL, RR, RL): a tire at or below
    `min_load_n` for `hold_s` while the trunk moves at least `min_speed` is one "lift_off" event,
    once per wheel and episode (a wheel that touches down and lifts again is not counted again)."""

    WHEELS = ("FR", "FL", "RR", "RL")

    def __init__(self, min_load_n: float, hold_s: float, min_speed: float):
        self.min_load_n, self.hold_s, self.min_speed = min_load_n, hold_s, min_speed
        self.reset()

    @classmethod
    def from_params(cls, mp) -> "LiftOffWatch":
        """The watch a plant's `MujocoParams` (lift_off_n, lift_off_s, lift_off_min_speed) set up."""
        return cls(mp.lift_off_n, mp.lift_off_s, mp.lift_off_min_speed)

    def reset(self) -> None:
        self.lifted = [False] * 4
        self._since: list[float | None] = [None] * 4

    def update(self, t: float, loads, speed: float) -> list[PlantEvent]:
        out = []
        moving = speed >= self.min_speed
        for k in range(4):
            if loads is not None and loads[k] <= self.min_load_n and moving:
                if self._since[k] is None:
                    self._since[k] = t
                elif not self.lifted[k] and t - self._since[k] >= self.hold_s - 1e-9:
                    self.lifted[k] = True
                    out.append(PlantEvent(t, "lift_off", f"{self.WHEELS[k]} wheel"))
            else:
                self._since[k] = None
        return out

