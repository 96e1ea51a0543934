"""The delivery of the MPC's command identified from what a robot did (the paper's sec. "MPC Gain
Tuning"): the delivered command is read off the measured motion through the MPC's own model
(controller.sysid.delivered), then per input the delay by cross-correlation and one gain through
the origin by least squares on the delay-aligned signals; on a run's own 50 Hz telemetry
(`delivery_of_samples`, what `rollrace identify` and GET /api/runs/{id}/delivery report) with
moving-block bootstrap intervals, or on traces a step sweep drove (controller.rl.evaluate).
"""

from __future__ import annotations

import math

import numpy as np

from controller.model import BETA, PSI, V
from controller.params import Params
from controller.sysid.delivered import delivered_command, heading_lateral_accel

INPUTS = ("a_x", "m_psi", "m_theta")
UNITS = {"a_x": "m/s^2", "m_psi": "N m", "m_theta": "N m"}
# A fitted gain is reported as not identifiable (`why_not_identifiable`) when the fitted command
# explains less than this share of the delivered signal's energy (too little excitation: the
# gain is then mostly noise through the origin) ...
MIN_EXPLAINED = 0.1
# ... or when its interval is wider than MAX_CI_WIDTH times the gain itself, or holds 0.
MAX_CI_WIDTH = 1.0


def undelivered_inputs(plant: str | None, roll_model: str | None) -> dict[str, str]:
    """The inputs a plant does not act on at all, each with why: no run of it can identify their
    gain, whatever its excitation (the fit then relates the command to motion that something
    else made). The bicycle with the suspension roll model and the four-wheel plant roll by their
    legs tracking the lean target (controller.plants: "M_theta is not applied")."""
    if plant == "bicycle" and (roll_model or "suspension") == "suspension":
        return {"m_theta": "the bicycle plant has no roll joint driven by M_theta: its roll follows the lean "
                           "target (plant.roll_model suspension), so the gain relates M_theta to a lean it did not make"}
    if plant == "fourwheel":
        return {"m_theta": "the fourwheel plant does not apply M_theta: its legs' suspension tracks the lean target"}
    return {}


def why_not_identifiable(fit: dict, undelivered: str | None = None) -> str | None:
    """Why one input's fitted gain says nothing about its delivery, or None when it may be read:
    the plant does not deliver the input (`undelivered`, from undelivered_inputs), it was never
    commanded, the command explains under MIN_EXPLAINED of the delivered signal, or the gain's
    interval (when there is one) holds 0 or is wider than MAX_CI_WIDTH times the gain."""
    if undelivered:
        return undelivered
    gain = fit.get("gain")
    if gain is None or not math.isfinite(gain):
        return "never commanded above the MPC's v_min on this run: nothing to fit"
    explained = fit.get("explained")
    if explained is not None and math.isfinite(explained) and explained < MIN_EXPLAINED:
        return (f"too little excitation: the fitted command explains {100 * max(explained, 0.0):.0f} % of the "
                f"delivered signal (under {100 * MIN_EXPLAINED:.0f} %)")
    lo, hi = (fit.get("gain_ci") or [math.nan, math.nan])[:2]
    if lo is not None and hi is not None and math.isfinite(lo) and math.isfinite(hi):
        if lo <= 0.0 <= hi:
            return f"the 95 % interval ({lo:.2f} to {hi:.2f}) holds 0: the run does not tell the gain's sign"
        if hi - lo > MAX_CI_WIDTH * abs(gain):
            return (f"the 95 % interval ({lo:.2f} to {hi:.2f}) is wider than the gain {gain:.2f} itself: "
                    "too little excitation for this run to fix it")
    return None


def fit_delay_gain(pairs, dt: float, max_delay_s: float) -> tuple[float, float]:
    """(delay [s], gain) of delivered vs commanded (sec. MPC Gain Tuning): the lag k >= 0 that
    maximizes the cross-correlation sum_t c[t] d[t+k] (summed over every (c, d) pair), then the
    least-squares gain through the origin g = sum c d / sum c^2 on the signals aligned by k."""
    pairs = [(np.asarray(c, dtype=float), np.asarray(d, dtype=float)) for c, d in pairs]
    n_lag = max(0, int(round(max_delay_s / dt)))
    score = np.zeros(n_lag + 1)
    for c, d in pairs:
        for k in range(min(n_lag, len(c) - 1) + 1):
            score[k] += float(np.dot(c[: len(c) - k], d[k:]))
    k = int(np.argmax(score))
    num = sum(float(np.dot(c[: len(c) - k], d[k:])) for c, d in pairs)
    den = sum(float(np.dot(c[: len(c) - k], c[: len(c) - k])) for c, _ in pairs)
    return k * dt, (num / den if den > 0 else math.nan)


def world_velocity(z: np.ndarray) -> np.ndarray:
    """(..., 2) horizontal world velocity from z (v forward in the heading frame, beta)."""
    v, psi, beta = z[..., V], z[..., PSI], z[..., BETA]
    v_lat = v * np.tan(beta)
    return np.stack([v * np.cos(psi) - v_lat * np.sin(psi), v * np.sin(psi) + v_lat * np.cos(psi)], axis=-1)


def delivered_of_trace(zs: np.ndarray, dt: float, params: Params) -> np.ndarray:
    """(n-2, 3) delivered [a_x, M_psi, M_theta] at samples 1..n-2 of a 50 Hz state trace (n, 8);
    a_y by central differences of the world velocity, in the heading frame."""
    vw = world_velocity(zs)
    a_y = heading_lateral_accel(vw[:-2], vw[2:], zs[:-2, PSI], zs[2:, PSI], 2.0 * dt)
    return delivered_command(zs[:-2], zs[1:-1], zs[2:], a_y, dt, params.vehicle)


STATE_COLUMNS = ("x", "y", "psi", "psi_dot", "theta", "theta_dot", "v", "beta")  # z, as the telemetry names it
COMMAND_COLUMNS = ("a_x_cmd", "m_psi_cmd", "m_theta_cmd")


def delivery_of_samples(samples: dict, params: Params, max_delay_s: float = 0.4, resamples: int = 0,
                        block_s: float = 1.0, level: float = 0.95, seed: int = 0,
                        commands: tuple[str, ...] = COMMAND_COLUMNS, plant: str | None = None,
                        roll_model: str | None = None) -> dict:
    """The paper's identification (sec. MPC Gain Tuning) on a run's own 50 Hz telemetry: per
    input the delay and the delivery gain of delivered vs commanded, from laps, as the paper
    fit them on its experimental laps. Samples below the MPC's v_min are left out (the model's
    beta and psi_dot equations divide by v). {input: {"gain", "delay_s", "rmse", "n",
    "explained" (the share of the delivered signal's energy the fitted gain explains),
    "identifiable", "why_not" (why_not_identifiable: None when identifiable)}}; plant: the
    plant that drove the run (roll_model: its roll model, params.plant's by default), for the
    inputs it does not deliver (undelivered_inputs).

    resamples > 0 adds confidence intervals ("gain_ci", "delay_ci_s": [lo, hi] at `level`) by a
    moving-block bootstrap: blocks of block_s seconds drawn with replacement (blocks keep the
    signals' autocorrelation, which single samples would not), each draw fit as above.

    commands: the commanded columns, the low level's (COMMAND_COLUMNS: after the latency) or the
    MPC's as issued (controller.telemetry.ISSUED_COLUMNS: the delay then includes the latency)."""
    zs = np.stack([np.asarray(samples[c], dtype=float) for c in STATE_COLUMNS], axis=-1)
    cmd = np.stack([np.asarray(samples[c], dtype=float) for c in commands], axis=-1)[1:-1]
    t = np.asarray(samples["t"], dtype=float)
    dt = float(np.median(np.diff(t)))
    delivered = delivered_of_trace(zs, dt, params)
    keep = (zs[1:-1, V] >= params.mpc.bounds.v_min) & np.all(np.isfinite(delivered), axis=-1)
    rng = np.random.default_rng(seed)
    undelivered = undelivered_inputs(plant, roll_model or params.plant.roll_model)
    out = {}
    for i, name in enumerate(INPUTS):
        c = np.where(keep, cmd[:, i], 0.0)
        d = np.where(keep, delivered[:, i], 0.0)
        if not np.any(np.abs(c) > 1e-9):
            out[name] = {"gain": math.nan, "delay_s": math.nan, "rmse": math.nan, "n": int(keep.sum()),
                         "explained": math.nan}
        else:
            delay, gain = fit_delay_gain([(c, d)], dt, max_delay_s)
            k = int(round(delay / dt))
            ca, da = c[: len(c) - k], d[k:]
            rmse = float(np.sqrt(np.mean((da - ca) ** 2)))
            energy = float(np.dot(da, da))
            explained = 1.0 - float(np.dot(da - gain * ca, da - gain * ca)) / energy if energy > 0 else math.nan
            out[name] = {"gain": gain, "delay_s": delay, "rmse": rmse, "n": int(keep.sum()), "explained": explained}
            if resamples > 0:
                out[name].update(delay_gain_intervals(c, d, dt, max_delay_s, resamples, block_s, level, rng))
        why = why_not_identifiable(out[name], undelivered.get(name))
        out[name].update(identifiable=why is None, why_not=why)
    return out


def delay_gain_intervals(c: np.ndarray, d: np.ndarray, dt: float, max_delay_s: float, resamples: int,
                         block_s: float, level: float, rng: np.random.Generator) -> dict:
    """Intervals of fit_delay_gain's (delay, gain) by a moving-block bootstrap over time. Every lag
    is scored over the same samples t < n - max lag (products c[t] d[t + k]), so a resample's
    cross-correlation is a sum of its blocks' and no lag is favoured by a longer overlap."""
    n_lag = min(int(round(max_delay_s / dt)), len(c) - 2)
    m = len(c) - n_lag
    prods = np.stack([c[:m] * d[k:k + m] for k in range(n_lag + 1)])  # (lags, m)
    cum = np.concatenate([np.zeros((n_lag + 1, 1)), np.cumsum(prods, axis=1)], axis=1)
    cum2 = np.concatenate([[0.0], np.cumsum(c[:m] ** 2)])
    length = min(m, max(1, int(round(block_s / dt))))
    n_blocks = max(1, m // length)
    picks = rng.integers(0, m - length + 1, size=(resamples, n_blocks))
    score = (cum[:, picks + length] - cum[:, picks]).sum(axis=2)  # (lags, resamples)
    energy = (cum2[picks + length] - cum2[picks]).sum(axis=1)  # (resamples,)
    k = np.argmax(score, axis=0)
    ok = energy > 0
    gains = score[k, np.arange(resamples)][ok] / energy[ok]
    delays = k[ok] * dt
    if not len(gains):
        return {"gain_ci": [math.nan, math.nan], "delay_ci_s": [math.nan, math.nan]}
    lo, hi = 100 * (1 - level) / 2, 100 * (1 + level) / 2
    return {"gain_ci": [float(np.percentile(gains, lo)), float(np.percentile(gains, hi))],
            "delay_ci_s": [float(np.percentile(delays, lo)), float(np.percentile(delays, hi))]}


MIN_SAMPLES = 50  # fewer: nothing to identify
RESAMPLES = 100  # bootstrap draws of a run's delivery table: ~0.3 s for a 10-lap run


def run_delivery(samples: dict, params: Params, plant: str | None, roll_model: str | None = None,
                 resamples: int = RESAMPLES) -> dict:
    """A run's delivery as the run page and the run report show it: {"inputs":
    delivery_of_samples(...) or None, "paper": the paper's gains (params.delivery), "note": why
    there are no inputs, or None}. samples: the run's columns (t, STATE_COLUMNS, COMMAND_COLUMNS),
    a missing value as None or NaN."""
    d = params.delivery
    paper = {"a_x": d.a_x, "m_psi": d.m_psi, "m_theta": d.m_theta}
    missing = [c for c in ("t", *STATE_COLUMNS, *COMMAND_COLUMNS) if c not in samples]
    if missing:
        return {"inputs": None, "paper": paper, "note": f"the run has no {', '.join(missing)} to identify from"}
    if len(samples["t"]) < MIN_SAMPLES:
        return {"inputs": None, "paper": paper, "note": "too few samples to identify anything"}
    cols = {k: [math.nan if x is None else x for x in samples[k]] for k in ("t", *STATE_COLUMNS, *COMMAND_COLUMNS)}
    return {"inputs": delivery_of_samples(cols, params, resamples=resamples, plant=plant, roll_model=roll_model),
            "paper": paper, "note": None}
