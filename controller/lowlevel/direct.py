"""Ideal low level for body-level plants (bicycle, four-wheel): the command passes through.

Those plants execute [a_x, M_psi, M_theta] and the lean target themselves (with the
delivery gains), so nothing is left to do at the joint level.
"""

from __future__ import annotations

from controller.lowlevel.command import LowLevelCommand


class DirectLowLevel:
    def update(self, command: LowLevelCommand, plant) -> LowLevelCommand:
        del plant
        return command
