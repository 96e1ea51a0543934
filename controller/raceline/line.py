"""A raceline as the controller uses it: arrays along its own arc length, and the one error of
solving or loading one."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


class RacelineError(RuntimeError):
    """A raceline that cannot be computed (solver failure) or loaded (bad file)."""


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no truth value
class Raceline:
    """Arrays vs the raceline's own arc length s (from 0, endpoint excluded: periodic)."""

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray  # robot yaw (the paper's psi^d), unwrapped; the path tangent is psi + beta
    v: np.ndarray
    kappa: np.ndarray  # curvature of the raceline path, (psi_dot + beta_dot) / v = a_y / v^2
    t: np.ndarray  # cumulative time from 0
    n: np.ndarray  # lateral offset from the centerline (left positive)
    a_x: np.ndarray  # input over [s_k, s_k+1)
    beta: np.ndarray
    psi_dot: np.ndarray
    length_m: float
    lap_time_s: float
    track: str
    params: dict
    solve_time_s: float = 0.0
    status: str = "Solve_Succeeded"
    iterations: int = 0
    extra: dict = field(default_factory=dict)  # more arrays of the same length (m_psi, s_center)

    ARRAYS = ("s", "x", "y", "psi", "v", "kappa", "t", "n", "a_x", "beta", "psi_dot")

    @property
    def chi(self) -> np.ndarray:
        """Heading of the path tangent (course angle), psi + beta."""
        return self.psi + self.beta

    @property
    def turn(self) -> float:
        """Heading gained per lap (2 pi per net left turn)."""
        return 2.0 * math.pi * round((self.psi[-1] - self.psi[0]) / (2.0 * math.pi))

    def interp(self, s) -> dict[str, np.ndarray]:
        """All arrays (and chi) at arc length(s) s, periodic; psi and t continue across laps."""
        s = np.asarray(s, dtype=float)
        laps = np.floor(s / self.length_m)
        sm = s - laps * self.length_m
        s_ext = np.append(self.s, self.length_m)
        out: dict[str, np.ndarray] = {"s": s}
        for name in self.ARRAYS[1:] + tuple(self.extra):
            a = getattr(self, name) if name in self.ARRAYS else np.asarray(self.extra[name])
            end = {"psi": a[0] + self.turn, "t": self.lap_time_s}.get(name, a[0])
            out[name] = np.interp(sm, s_ext, np.append(a, end))
        out["psi"] = out["psi"] + laps * self.turn
        out["t"] = out["t"] + laps * self.lap_time_s
        out["chi"] = out["psi"] + out["beta"]
        return out
