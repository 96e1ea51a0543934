"""Low level (50 Hz): from the MPC's command to what a plant executes."""

from __future__ import annotations

import math

import numpy as np

from controller.model import PSI_DOT, THETA, V
from controller.params import CHOICES
from controller.plants.base import LowLevelCommand

LEAN_SOURCES = CHOICES["plant.lean_source"]


def body_command(u: np.ndarray, z_next: np.ndarray, roll: bool, lean_source: str = "theta_star",
                 g: float = 9.81) -> LowLevelCommand:
    """The low level's input: the command u_{k+j|k} and the predicted z_{k+j+1|k}.

    With roll OFF the legs hold a level stance whatever roll the MPC's model predicts.
    With roll ON they lean to the predicted theta, or to theta* of the predicted state.
    """
    if not roll:
        lean = 0.0
    elif lean_source == "predicted":
        lean = float(z_next[THETA])
    elif lean_source == "theta_star":
        lean = -math.atan(float(z_next[V]) * float(z_next[PSI_DOT]) / g)  # eq. (thetastar)
    else:
        raise ValueError(f"unknown lean source {lean_source!r} (use {' or '.join(LEAN_SOURCES)})")
    return LowLevelCommand(
        a_x=float(u[0]), m_psi=float(u[1]), m_theta=float(u[2]), lean_target=lean,
        v_target=float(z_next[V]), psi_dot_target=float(z_next[PSI_DOT]),
    )
