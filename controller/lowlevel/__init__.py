"""Low level (50 Hz): from the MPC's command to what a plant executes."""

from __future__ import annotations

import numpy as np

from controller.model import PSI_DOT, THETA, V
from controller.plants.base import LowLevelCommand


def body_command(u: np.ndarray, z_next: np.ndarray, roll: bool) -> LowLevelCommand:
    """The low level's input: the command u_{k+j|k} and the predicted z_{k+j+1|k}.

    With roll OFF the legs hold a level stance whatever roll the MPC's model predicts.
    """
    return LowLevelCommand(
        a_x=float(u[0]), m_psi=float(u[1]), m_theta=float(u[2]),
        lean_target=float(z_next[THETA]) if roll else 0.0,
        v_target=float(z_next[V]), psi_dot_target=float(z_next[PSI_DOT]),
    )
