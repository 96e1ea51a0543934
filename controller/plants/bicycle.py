"""Fast plant: the paper's planar bicycle dynamics driven by the *delivered* command.

Delivery: the low level's command is scaled by the identified delivery gains
(a_x 0.95, M_psi 0.76, M_theta 1.05) and optionally perturbed by seeded noise.

Roll comes in two forms (docs/physics.md):
  * "paper": the paper's roll equation (eq. roll) with the delivered M_theta, to check the
    MPC against its own model. It is an undamped pendulum around theta*.
  * "suspension" (default): the legs track the low level's lean target as a damped
    second-order system; roll OFF holds the body level.
Nothing in the planar motion depends on roll or load transfer here, so roll ON cannot
change lap times on this plant: it only changes LTR.
"""

from __future__ import annotations

import numpy as np

from controller.model import PSI_DOT, THETA, THETA_DOT, V, BETA, f, lateral_accel, ltr
from controller.params import CHOICES, Params
from controller.lowlevel.direct import DirectLowLevel
from controller.lowlevel.command import LowLevelCommand
from controller.plants.base import PlantEvent, PlantTelemetry

ROLL_MODELS = CHOICES["plant.roll_model"]


class BicyclePlant:
    name = "bicycle"

    def __init__(self, params: Params = Params(), roll_model: str | None = None, seed: int = 0):
        self.params = params
        self.roll_model = roll_model or params.plant.roll_model
        if self.roll_model not in ROLL_MODELS:
            raise ValueError(f"unknown roll model {self.roll_model!r} (use one of {', '.join(ROLL_MODELS)})")
        self._rng = np.random.default_rng(seed)
        self._z = np.zeros(8)
        self._t = 0.0
        self._events: list[PlantEvent] = []
        self._over_since: float | None = None
        self._lifted = False
        self.rolled_over = False
        self._last_u = np.zeros(3)

    def make_lowlevel(self, params: Params) -> DirectLowLevel:
        del params
        return DirectLowLevel()

    def reset(self, z0) -> None:
        self._z = np.array(z0, dtype=float)
        self._t = 0.0
        self._events.clear()
        self._over_since = None
        self._lifted = False
        self.rolled_over = False

    @property
    def t(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        return self._z.copy()

    def _delivered(self, cmd: LowLevelCommand) -> np.ndarray:
        g = self.params.delivery
        u = np.array([g.a_x * cmd.a_x, g.m_psi * cmd.m_psi, g.m_theta * cmd.m_theta])
        std = self.params.plant.noise_std
        if std > 0:
            u = u * (1.0 + std * self._rng.standard_normal(3))
        return u

    def _rhs(self, z, u, lean_target):
        dz = f(z, u, self.params.vehicle)
        if self.roll_model == "suspension":
            s = self.params.plant.suspension
            dz[THETA_DOT] = s.wn**2 * (lean_target - z[THETA]) - 2 * s.zeta * s.wn * z[THETA_DOT]
        if z[V] <= 0.0 and dz[V] < 0.0:  # wheels do not drive backwards
            dz[V] = 0.0
        return dz

    def step(self, command: LowLevelCommand, dt: float) -> None:
        u = self._delivered(command)
        self._last_u = u
        z, lean = self._z, command.lean_target
        k1 = self._rhs(z, u, lean)
        k2 = self._rhs(z + 0.5 * dt * k1, u, lean)
        k3 = self._rhs(z + 0.5 * dt * k2, u, lean)
        k4 = self._rhs(z + dt * k3, u, lean)
        self._z = z + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        self._z[V] = max(self._z[V], 0.0)
        self._t += dt
        self._check_rollover()

    def telemetry(self) -> PlantTelemetry:
        z, p = self._z, self.params.vehicle
        a_y = float(lateral_accel(z[BETA], z[PSI_DOT], z[V], self._last_u[1], p))
        return PlantTelemetry(a_y=a_y, ltr=float(ltr(a_y, z[THETA], p)))

    def _check_rollover(self) -> None:
        # |LTR| >= 1 is an inner wheel lifting; held for rollover_s the robot tips over.
        tel = self.telemetry()
        over = abs(tel.ltr) >= 1.0
        if over and not self._lifted:
            self._events.append(PlantEvent(self._t, "lift_off", f"LTR {tel.ltr:+.2f}"))
        self._lifted = over
        if over:
            self._over_since = self._t if self._over_since is None else self._over_since
            if self._t - self._over_since >= self.params.plant.rollover_s and not self.rolled_over:
                self.rolled_over = True
                self._events.append(PlantEvent(self._t, "rollover", f"|LTR| >= 1 for {self.params.plant.rollover_s:.2f} s"))
        else:
            self._over_since = None

    def pop_events(self) -> list[PlantEvent]:
        out, self._events = self._events, []
        return out
