"""What every plant takes and gives: the low level's command in, state and telemetry out."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np


@dataclass(frozen=True)
class LowLevelCommand:
    """The body-level command a plant executes, as the 50 Hz low level hands it on.

    lean_target is the roll angle the legs should hold (the MPC's predicted theta_{k+1|k}
    with roll ON, 0 with roll OFF); plants with their own roll physics use it, the paper's
    roll equation uses M_theta instead.
    """

    a_x: float = 0.0
    m_psi: float = 0.0
    m_theta: float = 0.0
    lean_target: float = 0.0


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


class Plant(Protocol):
    name: str

    def reset(self, z0: np.ndarray) -> None: ...

    def step(self, command: LowLevelCommand, dt: float) -> None: ...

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
