"""The low level's input (50 Hz): the MPC's command and the state it predicts, as one object."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from controller.model import PSI_DOT, THETA, V, theta_star
from controller.params import CHOICES, VehicleParams


@dataclass(frozen=True)
class LowLevelCommand:
    """The MPC's body-level command and the state it predicts, as the 50 Hz low level gets it.

    lean_target is the roll angle the legs should hold (with roll ON theta* of the MPC's
    predicted state, or its predicted theta: params.plant.lean_source; 0 with roll OFF);
    plants with their own roll physics use it, the paper's
    roll equation uses M_theta instead. v_target and psi_dot_target are the predicted
    v_{k+1|k} and psi_dot_{k+1|k}, which a joint-level controller turns into wheel speeds.
    """

    a_x: float = 0.0
    m_psi: float = 0.0
    m_theta: float = 0.0
    lean_target: float = 0.0
    v_target: float = 0.0
    psi_dot_target: float = 0.0


LEAN_SOURCES = CHOICES["plant.lean_source"]


@lru_cache(maxsize=8)
def _vehicle(g: float) -> VehicleParams:
    # theta* reads only g from the vehicle; body_command is given g alone (50 Hz: built once).
    return VehicleParams(g=g)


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
        lean = theta_star(float(z_next[V]), float(z_next[PSI_DOT]), _vehicle(g))
    else:
        raise ValueError(f"unknown lean source {lean_source!r} (use {' or '.join(LEAN_SOURCES)})")
    return LowLevelCommand(
        a_x=float(u[0]), m_psi=float(u[1]), m_theta=float(u[2]), lean_target=lean,
        v_target=float(z_next[V]), psi_dot_target=float(z_next[PSI_DOT]),
    )
