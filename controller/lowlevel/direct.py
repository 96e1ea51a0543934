"""Ideal low level for the bicycle plant: hands the MPC command on unchanged at 50 Hz.

The bicycle plant executes body-level commands itself (with the delivery gains), so its
low level only adds the lean target: the MPC's predicted roll theta_{k+1|k} with roll ON,
a level stance (0) with roll OFF.
"""

from __future__ import annotations

import numpy as np

from controller.plants.base import LowLevelCommand


class DirectLowLevel:
    def __init__(self, roll: bool):
        self.roll = roll

    def command(self, u: np.ndarray, theta_next: float) -> LowLevelCommand:
        lean = float(theta_next) if self.roll else 0.0
        return LowLevelCommand(a_x=float(u[0]), m_psi=float(u[1]), m_theta=float(u[2]), lean_target=lean)
