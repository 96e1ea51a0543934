"""Excitation maneuvers: open-loop commands that make a plant yaw, slip and roll, for fitting
the MPC's model to it (controller.sysid.fit).

A maneuver stands in for the MPC: at the MPC rate it sends [a_x, M_psi, M_theta] and the state
the model predicts under it from the measured state (what a plan gives the low level), through
the plant's own low level at the policy rate, after the plant's latency. Speed is held near a
stepped reference by a proportional a_x; yaw and roll are excited with

  * "steps": random steps of a yaw-rate level (held 0.4 - 1.6 s) and, independently, of M_theta;
  * "chirp": a yaw-rate sine swept from 0.1 to 2 Hz, M_theta a slower sweep;

the yaw-rate level is turned into M_psi with the prior model's steady-state gain at the
measured speed, and capped so that v psi_dot stays under `a_y_max`: a maneuver should excite the
robot, not tip it. On a joint-level plant the low level tracks the model's predicted state, so
what the fit identifies there is the command-to-motion map through the low level (the model the
MPC needs), not the robot's bare inertia.

The samples have the telemetry's columns (progress_m and cte are 0: there is no track), so a
maneuver is a run file that `rollrace identify` reads like any other.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from controller.lowlevel.command import body_command
from controller.model import PSI_DOT, V, discrete_step, lateral_coeffs, theta_star
from controller.params import Params, VehicleParams
from controller.telemetry import SAMPLE_COLUMNS, WHEEL_COLUMNS

KINDS = ("steps", "chirp")


@dataclass(frozen=True)
class Maneuver:
    kind: str = "steps"
    duration_s: float = 40.0
    v_levels: tuple[float, ...] = (1.0, 1.8, 2.5, 1.4, 2.1)  # speed reference steps [m/s]
    v_hold_s: float = 6.0
    k_v: float = 1.5  # a_x = k_v (v_ref - v) [1/s]
    a_y_max: float = 2.0  # cap on v |psi_dot_ref| [m/s^2]
    m_theta_frac: float = 0.6  # M_theta amplitude as a fraction of bounds.m_theta_max
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown maneuver {self.kind!r} (use one of {', '.join(KINDS)})")
        if not self.duration_s >= 2.0:
            raise ValueError(f"a maneuver lasts at least 2 s, not {self.duration_s!r}")
        if not (self.v_levels and min(self.v_levels) > 0 and self.v_hold_s > 0 and self.k_v > 0
                and self.a_y_max > 0 and 0 <= self.m_theta_frac <= 1):
            raise ValueError("maneuver: speed levels, hold, k_v and a_y_max must be positive, m_theta_frac in [0, 1]")


def steady_m_psi(v: float, psi_dot: float, p: VehicleParams) -> float:
    """M_psi that holds yaw rate psi_dot at speed v in the model (eqs. beta, psi at rest)."""
    a11, a12, a21, a22 = lateral_coeffs(v, p)
    beta = -a12 * psi_dot / a11
    return float(-p.i_z * (a21 * beta + a22 * psi_dot))


def _levels(rng: np.random.Generator, duration_s: float, hold=(0.4, 1.6)) -> tuple[np.ndarray, np.ndarray]:
    """Random steps: switch times and levels in [-1, 1]."""
    times, t = [0.0], 0.0
    while t < duration_s:
        t += rng.uniform(*hold)
        times.append(t)
    return np.asarray(times), rng.uniform(-1.0, 1.0, len(times))


class _Schedule:
    """The maneuver's references at time t: (v_ref, psi_dot level in [-1, 1], M_theta level in [-1, 1])."""

    def __init__(self, m: Maneuver):
        self.m = m
        rng = np.random.default_rng(m.seed)
        self.yaw = _levels(rng, m.duration_s)
        self.roll = _levels(rng, m.duration_s, hold=(0.6, 2.0))

    @staticmethod
    def _at(steps, t: float) -> float:
        times, levels = steps
        return float(levels[np.searchsorted(times, t, side="right") - 1])

    def __call__(self, t: float) -> tuple[float, float, float]:
        m = self.m
        v_ref = m.v_levels[int(t // m.v_hold_s) % len(m.v_levels)]
        if m.kind == "steps":
            return v_ref, self._at(self.yaw, t), self._at(self.roll, t)
        # chirp: instantaneous frequency f0 + (f1 - f0) t / T, phase its integral
        frac = t / m.duration_s
        yaw = math.sin(2 * math.pi * (0.1 * t + 0.5 * (2.0 - 0.1) * frac * t))
        roll = math.sin(2 * math.pi * (0.05 * t + 0.5 * (0.8 - 0.05) * frac * t))
        return v_ref, yaw, roll


def maneuver_command(z: np.ndarray, t: float, schedule: _Schedule, params: Params, roll: bool) -> np.ndarray:
    """u = [a_x, M_psi, M_theta] at time t from the measured state z."""
    m, b = schedule.m, params.mpc.bounds
    v_ref, yaw, lean = schedule(t)
    v = max(float(z[V]), b.v_min)
    a_x = float(np.clip(m.k_v * (min(v_ref, b.v_max) - float(z[V])), b.a_x_min, b.a_x_max))
    # no yaw below 0.6 m/s (the steady M_psi grows as 1/v there), full amplitude from 1 m/s
    r_max = min(params.mpc.soft.psi_dot_max, m.a_y_max / v) * float(np.clip((v - 0.6) / 0.4, 0.0, 1.0))
    m_psi = steady_m_psi(v, yaw * r_max, params.vehicle)
    m_theta = lean * m.m_theta_frac * b.m_theta_max if roll else 0.0
    return np.array([a_x, m_psi, m_theta])


def run_maneuver(plant, params: Params, maneuver: Maneuver = Maneuver(), roll: bool = True,
                 on_progress=None) -> dict:
    """Drive `plant` through the maneuver from a standing start at the origin; returns
    {"samples": columns, "events": [...], "status": "completed" | "rollover"}. on_progress(t, T)
    is called once per simulated second."""
    dt = params.plant.dt
    ticks_per = {k: max(1, round(1.0 / (hz * dt))) for k, hz in
                 (("cmd", params.rates.mpc_hz), ("low", params.rates.policy_hz))}
    schedule = _Schedule(maneuver)
    plant.reset(np.zeros(8))
    lowlevel = plant.make_lowlevel(params)
    pending: deque = deque()  # (act time, low-level command)
    cmd = body_command(np.zeros(3), np.zeros(8), roll, params.plant.lean_source, params.vehicle.g)
    cols: dict[str, list] = {c: [] for c in SAMPLE_COLUMNS}
    events, status, target = [], "completed", None
    n_ticks = int(round(maneuver.duration_s / dt))
    for tick in range(n_ticks):
        t = tick * dt
        z = plant.state
        if tick % ticks_per["cmd"] == 0:
            u = maneuver_command(z, t, schedule, params, roll)
            z_next = np.asarray(discrete_step(z, u, params.vehicle, params.mpc.dt, params.mpc.scheme), float)
            pending.append((t + params.plant.latency_s, body_command(u, z_next, roll, params.plant.lean_source,
                                                                      params.vehicle.g)))
        while pending and pending[0][0] <= t + 1e-9:
            cmd = pending.popleft()[1]
        if tick % ticks_per["low"] == 0:
            target = lowlevel.update(cmd, plant)
            _record(cols, plant, t, cmd, params.vehicle)
        if on_progress is not None and tick % round(1.0 / dt) == 0:
            on_progress(t, maneuver.duration_s)
        plant.step(target, dt)
        events += [{"t": e.t, "kind": e.kind, "detail": e.detail} for e in plant.pop_events()]
        if plant.rolled_over:
            status = "rollover"
            break
    return {"samples": {c: np.asarray(v, dtype=float) for c, v in cols.items()}, "events": events, "status": status}


def _record(cols: dict, plant, t: float, cmd, vehicle: VehicleParams) -> None:
    z, tel = plant.state, plant.telemetry()
    row = dict(zip(("x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta"), (float(x) for x in z)))
    row.update(t=t, a_y=tel.a_y, ltr=tel.ltr, theta_star=float(theta_star(z[V], z[PSI_DOT], vehicle)),
               progress_m=0.0, cte=0.0, a_x_cmd=cmd.a_x, m_psi_cmd=cmd.m_psi, m_theta_cmd=cmd.m_theta,
               lean_target=cmd.lean_target, solve_ms=0.0)
    for c in SAMPLE_COLUMNS:
        cols[c].append(float(row[c]))
    if tel.wheel_loads is not None:
        for c, val in zip(WHEEL_COLUMNS, tel.wheel_loads):
            cols.setdefault(c, []).append(float(val))
