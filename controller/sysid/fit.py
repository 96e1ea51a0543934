"""Grey-box fit of the MPC's vehicle model (m, I_z, I_x, h, w, L_f, L_r, C_af, C_ar) to what a
plant did, and the model's prediction errors on a run.

Fit. From states measured every sample (50 Hz), the model is rolled forward `horizon_s` under the
recorded commands, with the speed taken from the measurement at every step (v is the lateral
equations' scheduling variable; the a_x delivery is not a model parameter), and the predicted
channels (psi_dot and theta by default, FIT_CHANNELS; beta and a_y on request) are compared
with the measured ones, each channel scaled by its spread. w enters only the LTR: the formula's 2h/w (a_y/g cos theta + sin theta) is fitted to the
run's measured LTR (contact loads where the plant has them). Parameters are fitted in log space
by scipy's least squares, with a weak prior towards the starting values (a factor `prior_factor`
is one standard deviation), each within a factor `bound_factor` of its start: a plant the model
does not describe otherwise drives the fit to any value (a 35 t robot with 0.03 m CG height was
seen on MuJoCo roll OFF maneuvers). `at_bound` names the parameters the box stopped.

The prior is needed: the model does not determine all nine. The lateral equations are linear in
the combinations (C_af + C_ar)/m, (C_ar L_r - C_af L_f)/m, (C_ar L_r - C_af L_f)/I_z,
(C_af L_f^2 + C_ar L_r^2)/I_z and 1/I_z; the roll equation in m h / I_x and 1/I_x; so a delivered
moment at gain g looks like every mass, inertia and stiffness divided by g, and m and h trade
against each other. `FitResult.combinations` gives the determined quantities; `data_share` how much of
each parameter's prior uncertainty the data removed (data_share), and `held_by_prior` the ones
where it is under half: there the value is the prior's, not a measurement.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping, Sequence

import numpy as np

from controller.model import BETA, PSI_DOT, THETA, V, discrete_step, lateral_accel, ltr
from controller.params import ModelScheme, VehicleParams

FIT_NAMES = ("m", "i_z", "i_x", "h", "w", "l_f", "l_r", "c_af", "c_ar")
CHANNELS = ("psi_dot", "beta", "theta", "a_y")
# What the fit compares by default: yaw rate and roll, the states the MPC steers by. On the MuJoCo
# robot the measured slip angle and lateral acceleration are mostly the legs' motion (the trunk
# sways as the legs lean): a_y correlates with v psi_dot at 0.73 only, and the paper model's beta
# predicts worse than beta = 0. Fitted to, they pull the parameters to wherever that sway is
# explained; they are still reported (prediction_errors), and improve when left out.
FIT_CHANNELS = ("psi_dot", "theta")
_STATE = ("x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta")
_COMMANDS = ("a_x_cmd", "m_psi_cmd", "m_theta_cmd")
_STEP_SCHEME = ModelScheme("exp-rk4", 1)  # one sample step (0.02 s): exact lateral pair, RK4 rest
BETA_MIN_SPEED = 0.5  # below it the measured slip angle is noise (the velocity's direction)
PRIOR_WEIGHT = 0.01  # of a prior residual against the data's (each run's mean squared error): only flat directions feel it


class FitError(ValueError):
    """Samples that cannot be fitted (too short, uneven sampling, missing columns); one line."""


@dataclass(frozen=True)
class Series:
    """A run's samples as the fit reads them: z (n, 8), u (n, 3), a_y, ltr, sample step dt."""

    z: np.ndarray
    u: np.ndarray
    a_y: np.ndarray
    ltr: np.ndarray
    dt: float

    @classmethod
    def of(cls, samples: Mapping[str, Sequence[float]], t0: float = 0.0) -> "Series":
        missing = [c for c in ("t", *_STATE, *_COMMANDS, "a_y", "ltr") if c not in samples]
        if missing:
            raise FitError(f"the samples lack {', '.join(missing)}")
        t = np.asarray(samples["t"], float)
        keep = t >= t0
        if keep.sum() < 60:
            raise FitError(f"{int(keep.sum())} samples after t = {t0} s: too few to fit (at least 60)")
        steps = np.diff(t[keep])
        dt = float(np.median(steps))
        if not dt > 0 or np.max(np.abs(steps - dt)) > 0.25 * dt:
            raise FitError("the samples are not evenly spaced in time")
        col = lambda c: np.asarray(samples[c], float)[keep]  # noqa: E731
        z = np.stack([col(c) for c in _STATE], axis=1)
        u = np.stack([col(c) for c in _COMMANDS], axis=1)
        if not (np.all(np.isfinite(z)) and np.all(np.isfinite(u))):
            raise FitError("the samples hold non-finite states or commands")
        return cls(z=z, u=u, a_y=col("a_y"), ltr=col("ltr"), dt=dt)


def rollout(series: Series, p: VehicleParams, starts: np.ndarray, steps: int, force_speed: bool) -> np.ndarray:
    """Predicted [psi_dot, beta, theta, a_y] (steps, 4, K) from the measured state at each start,
    under the recorded commands; force_speed: v read from the measurement at every step."""
    z = series.z[starts].T.copy()
    out = np.empty((steps, 4, len(starts)))
    for j in range(steps):
        u = series.u[starts + j].T
        if force_speed:
            z[V] = series.z[starts + j, V]
        z = np.asarray(discrete_step(z, u, p, series.dt, _STEP_SCHEME), float)
        out[j] = (z[PSI_DOT], z[BETA], z[THETA], lateral_accel(z[BETA], z[PSI_DOT], z[V], u[1], p))
    return out


def _measured(series: Series, starts: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Measured channels (steps, 4, K) at the predicted samples, and where beta counts."""
    idx = starts[None, :] + np.arange(1, steps + 1)[:, None]
    meas = np.stack([series.z[idx, PSI_DOT], series.z[idx, BETA], series.z[idx, THETA], series.a_y[idx]], axis=1)
    return meas, series.z[idx, V] >= BETA_MIN_SPEED


def _starts(series: Series, stride_s: float, steps: int) -> np.ndarray:
    stride = max(1, round(stride_s / series.dt))
    last = len(series.z) - steps - 1
    if last < 0:
        raise FitError(f"the run ({len(series.z)} samples) is shorter than the horizon ({steps} samples)")
    return np.arange(0, last + 1, stride)


@dataclass(frozen=True)
class FitResult:
    vehicle: VehicleParams
    prior: VehicleParams
    names: tuple[str, ...]
    data_share: dict[str, float]
    held_by_prior: tuple[str, ...]
    at_bound: tuple[str, ...]  # fitted to the edge of the box: the data want it further
    cost: float
    cost_prior: float
    nfev: int

    @property
    def combinations(self) -> dict[str, dict[str, float]]:
        return {"identified": combinations(self.vehicle), "prior": combinations(self.prior)}


def combinations(p: VehicleParams) -> dict[str, float]:
    """The quantities the model's equations determine (module docstring)."""
    d = p.c_ar * p.l_r - p.c_af * p.l_f
    return {"(C_af+C_ar)/m": (p.c_af + p.c_ar) / p.m, "(C_ar L_r-C_af L_f)/I_z": d / p.i_z,
            "(C_af L_f^2+C_ar L_r^2)/I_z": (p.c_af * p.l_f**2 + p.c_ar * p.l_r**2) / p.i_z, "I_z": p.i_z,
            "m h / I_x": p.m * p.h / p.i_x, "I_x": p.i_x, "2h/w": 2 * p.h / p.w}


def fit_vehicle(runs: Sequence[Series], prior: VehicleParams, names: Sequence[str] = FIT_NAMES,
                horizon_s: float = 0.5, stride_s: float = 0.1, prior_factor: float = 3.0,
                channels: Sequence[str] = FIT_CHANNELS, bound_factor: float = 10.0) -> FitResult:
    """Least-squares fit of `names` (a subset of FIT_NAMES) to the runs over the predicted
    `channels` (a subset of CHANNELS); see the module docstring."""
    from scipy.optimize import least_squares

    bad = [n for n in names if n not in FIT_NAMES]
    if bad or not names:
        raise FitError(f"cannot fit {', '.join(bad) or 'nothing'} (choose from {', '.join(FIT_NAMES)})")
    if not runs:
        raise FitError("no run to fit")
    if not bound_factor > 1.0:
        raise FitError(f"the bound factor must exceed 1, not {bound_factor!r}")
    names = tuple(dict.fromkeys(names))
    if not channels or any(c not in CHANNELS for c in channels):
        raise FitError(f"fit channels must be among {', '.join(CHANNELS)}, not {', '.join(channels) or 'none'}")
    weight = np.array([1.0 if c in channels else 0.0 for c in CHANNELS])
    x0 = np.log([getattr(prior, n) for n in names])
    sigma = math.log(prior_factor)
    plan = []
    for s in runs:
        steps = max(1, round(horizon_s / s.dt))
        starts = _starts(s, stride_s, steps)
        meas, beta_ok = _measured(s, starts, steps)
        plan.append((s, starts, steps, meas, beta_ok))
    stacked = np.concatenate([m.transpose(1, 0, 2).reshape(4, -1) for _, _, _, m, _ in plan], axis=1)
    scale = np.maximum(np.std(stacked, axis=1), 1e-3)
    ltr_scale = max(float(np.std(np.concatenate([s.ltr for s in runs]))), 1e-3)

    def vehicle(x: np.ndarray) -> VehicleParams:
        return replace(prior, **{n: float(v) for n, v in zip(names, np.exp(x))})

    def data_residuals(x: np.ndarray) -> np.ndarray:
        p = vehicle(x)
        parts = []
        for s, starts, steps, meas, beta_ok in plan:
            err = (rollout(s, p, starts, steps, force_speed=True) - meas) * (weight / scale)[None, :, None]
            err[:, 1][~beta_ok] = 0.0
            parts.append(err.ravel() / math.sqrt(err.size))  # every run weighs the same whatever its length
            if "w" in names or "h" in names:
                lt = (s.ltr - ltr(s.a_y, s.z[:, THETA], p)) / ltr_scale
                parts.append(lt / math.sqrt(lt.size))
        return np.concatenate(parts)

    def residuals(x: np.ndarray) -> np.ndarray:
        return np.concatenate([data_residuals(x), PRIOR_WEIGHT * (x - x0) / sigma])

    try:
        span = math.log(bound_factor)
        sol = least_squares(residuals, x0, bounds=(x0 - span, x0 + span), method="trf", x_scale=1.0,
                            diff_step=1e-4, max_nfev=200)
    except ValueError as exc:  # a trial point the model cannot take (a non-finite rollout)
        raise FitError(f"the fit failed: {exc}") from None
    n = len(names)
    shares = dict(zip(names, (float(x) for x in data_share(sol.jac[:-n], (PRIOR_WEIGHT / sigma) ** 2))))
    return FitResult(vehicle=vehicle(sol.x), prior=prior, names=names, data_share=shares,
                     held_by_prior=tuple(k for k, x in shares.items() if x < 0.5),
                     at_bound=tuple(k for k, x, a in zip(names, sol.x, x0) if abs(abs(x - a) - span) < 1e-3),
                     cost=0.5 * float(np.sum(sol.fun[:-n] ** 2)),  # the data part of the residuals at the solution
                     cost_prior=0.5 * float(np.sum(data_residuals(x0) ** 2)), nfev=int(sol.nfev))


def data_share(jac_data: np.ndarray, prior_info: float) -> np.ndarray:
    """Per parameter, 1 - (posterior sd / prior sd) under the objective's Gauss-Newton Hessian:
    1 = set by the data alone, 0 = by the prior alone (a direction the data do not see)."""
    n = jac_data.shape[1]
    post = np.linalg.inv(jac_data.T @ jac_data + prior_info * np.eye(n))
    return np.clip(1.0 - np.sqrt(np.clip(np.diag(post), 0, None) * prior_info), 0.0, 1.0)


def prediction_errors(series: Series, p: VehicleParams, horizons_s: Sequence[float] = (0.1, 1.0),
                      stride_s: float = 0.1) -> dict[float, dict[str, float]]:
    """RMSE of psi_dot, beta (where v >= 0.5 m/s), theta and a_y predicted over each horizon by the
    model alone (speed included: what the MPC's plan would say), from the measured state under the
    recorded commands. 0.1 s is the MPC's one step; 1 s ten of them."""
    out: dict[float, dict[str, float]] = {}
    for h in horizons_s:
        steps = max(1, round(h / series.dt))
        starts = _starts(series, stride_s, steps)
        pred = rollout(series, p, starts, steps, force_speed=False)[-1]
        meas, beta_ok = _measured(series, starts, steps)
        meas, beta_ok = meas[-1], beta_ok[-1]
        err = pred - meas
        row = {}
        for i, c in enumerate(CHANNELS):
            e = err[i][beta_ok] if c == "beta" else err[i]
            row[c] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
        out[h] = row
    return out
