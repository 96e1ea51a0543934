"""What the loop keeps of a run as it goes: the 50 Hz telemetry sample (Recorder) and the
timing series (Timing). The loop owns time; these only write down what it hands them."""

from __future__ import annotations

import math
from array import array

from controller.laps import timing_stats
from controller.model import PSI, PSI_DOT, THETA, THETA_DOT, V, X, Y, BETA, theta_star
from controller.mpc.reference import RacelineReference
from controller.params import Params
from controller.telemetry import ISSUED_COLUMNS, SAMPLE_COLUMNS, WHEEL_COLUMNS


class Timing:
    """The realtime clock's lateness per plant tick and the driving plan's age per sample [ms].

    Kept as raw series (a float per tick, 500 Hz) so the summary's percentiles are exact; a
    run of 10 laps is ~40k ticks.
    """

    def __init__(self):
        self.lateness_ms = array("d")
        self.plan_age_ms = array("d")
        self._worst = math.nan  # worst lateness since the last sample

    def tick(self, late_s: float) -> None:
        ms = 1e3 * late_s
        self.lateness_ms.append(ms)
        if not ms <= self._worst:  # NaN (a new sample period) too
            self._worst = ms

    def sample(self, plan_age_ms: float) -> float:
        """Record a sample's plan age; the worst tick lateness since the last sample (NaN: none)."""
        self.plan_age_ms.append(plan_age_ms)
        worst, self._worst = self._worst, math.nan
        return worst

    def summary(self, deadline_misses: int) -> dict:
        return {"lateness_ms": timing_stats(self.lateness_ms), "plan_age_ms": timing_stats(self.plan_age_ms),
                "deadline_misses": deadline_misses}


class Recorder:
    """Telemetry at the low-level rate; keeps its own raceline hint for the cross-track error."""

    def __init__(self, track, ref: RacelineReference, params: Params, on_sample):
        self.track, self.ref, self.params, self.on_sample = track, ref, params, on_sample
        self.cols: dict[str, list] = {c: [] for c in SAMPLE_COLUMNS}
        self._s_hint: float | None = None

    def record(self, plant, t: float, progress: float, cmd, solve_ms: float, issued=None) -> None:
        """One sample; issued: the MPC's newest command for now, before the latency (run files only)."""
        z = plant.state
        tel = plant.telemetry()
        self._s_hint, cte = self.ref.nearest(z[X], z[Y], self._s_hint)
        row = {
            "t": t, "x": z[X], "y": z[Y], "psi": z[PSI], "psi_dot": z[PSI_DOT], "theta": z[THETA],
            "theta_dot": z[THETA_DOT], "v": z[V], "beta": z[BETA], "a_y": tel.a_y, "ltr": tel.ltr,
            "theta_star": float(theta_star(z[V], z[PSI_DOT], self.params.vehicle)), "progress_m": progress,
            "cte": cte, "a_x_cmd": cmd.a_x, "m_psi_cmd": cmd.m_psi, "m_theta_cmd": cmd.m_theta,
            "lean_target": cmd.lean_target, "solve_ms": solve_ms,
        }
        for c in SAMPLE_COLUMNS:
            self.cols[c].append(float(row[c]))
        if tel.wheel_loads is not None:
            for c, val in zip(WHEEL_COLUMNS, tel.wheel_loads):
                row[c] = float(val)
                self.cols.setdefault(c, []).append(float(val))
        if issued is not None:  # not in the row: the store keeps the columns the low level got
            for c, val in zip(ISSUED_COLUMNS, issued):
                self.cols.setdefault(c, []).append(float(val))
        if self.on_sample is not None:
            self.on_sample(row)
