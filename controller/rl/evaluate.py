"""How well a low level delivers the MPC's command: a step sweep on the MuJoCo plant.

For each low level (the policy, the model-based one) and each start speed, the robot drives on
the MuJoCo plant (500 Hz PD, 50 Hz low level) while one input at a time steps through levels
over the operating envelope (0, +A, 0, -A, ... with the others at 0). The delivered command is
read off the measured motion through the MPC's own model (controller/rl/delivered.py) and
compared with the command as the paper's sec. "MPC Gain Tuning" does: the delay by
cross-correlation, then one gain through the origin fitted by least squares on the
delay-aligned signals; next to it the tracking RMSE. The paper's identified gains
(params.delivery: 0.95 / 0.76 / 1.05) are printed beside ours.

The model-based low level gets the command as the loop gives it (body_command of u and the
MPC model's one-step prediction from the measured state, controller.lowlevel.command); the
policy reads u directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.lowlevel.command import body_command
from controller.model import BETA, PSI, V, discrete_step
from controller.params import Params
from controller.rl.delivered import delivered_command, heading_lateral_accel

INPUTS = ("a_x", "m_psi", "m_theta")
UNITS = {"a_x": "m/s^2", "m_psi": "N m", "m_theta": "N m"}


@dataclass(frozen=True)
class SweepConfig:
    """The sweep: start speeds [m/s], per input two step sizes as shares of its envelope
    (a_x: a_x_max, M_psi: the spec's 10 N m scale, M_theta: m_theta_max), each level held hold_s."""

    speeds: tuple[float, ...] = (0.75, 1.5, 2.25)
    levels: tuple[float, float] = (0.25, 0.5)
    m_psi_scale_nm: float = 10.0
    hold_s: float = 1.0
    settle_s: float = 1.0
    max_delay_s: float = 0.4


def step_sequence(amplitudes, hold_s: float, dt: float) -> np.ndarray:
    """(n,) steps 0, +A1, 0, -A1, 0, +A2, 0, -A2, 0, each held hold_s (samples of dt)."""
    k = max(1, int(round(hold_s / dt)))
    levels = [0.0]
    for a in amplitudes:
        levels += [a, 0.0, -a, 0.0]
    return np.repeat(np.asarray(levels, dtype=float), k)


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
                        commands: tuple[str, ...] = COMMAND_COLUMNS) -> dict:
    """The paper's identification (sec. MPC Gain Tuning) on a run's own 50 Hz telemetry: per
    input the delay and the delivery gain of delivered vs commanded, from laps, as the paper
    fit them on its experimental laps. Samples below the MPC's v_min are left out (the model's
    beta and psi_dot equations divide by v). {input: {"gain", "delay_s", "rmse", "n"}}.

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
    out = {}
    for i, name in enumerate(INPUTS):
        c = np.where(keep, cmd[:, i], 0.0)
        d = np.where(keep, delivered[:, i], 0.0)
        if not np.any(np.abs(c) > 1e-9):
            out[name] = {"gain": math.nan, "delay_s": math.nan, "rmse": math.nan, "n": int(keep.sum())}
            continue
        delay, gain = fit_delay_gain([(c, d)], dt, max_delay_s)
        k = int(round(delay / dt))
        rmse = float(np.sqrt(np.mean((d[k:] - c[: len(c) - k]) ** 2)))
        out[name] = {"gain": gain, "delay_s": delay, "rmse": rmse, "n": int(keep.sum())}
        if resamples > 0:
            out[name].update(delay_gain_intervals(c, d, dt, max_delay_s, resamples, block_s, level, rng))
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


def _amplitudes(name: str, sweep: SweepConfig, params: Params) -> list[float]:
    b = params.mpc.bounds
    top = {"a_x": b.a_x_max, "m_psi": sweep.m_psi_scale_nm, "m_theta": b.m_theta_max}[name]
    return [lvl * top for lvl in sweep.levels]


def run_trace(lowlevel, u_seq: np.ndarray, v0: float, params: Params, plant=None) -> dict:
    """Drive the MuJoCo plant at v0 under the command sequence u_seq (n, 3), one 50 Hz step
    each; returns the 50 Hz states, the commands and whether it rolled over."""
    from controller.plants.mujoco_go2w import MujocoGo2WPlant

    plant = plant or MujocoGo2WPlant(params)
    dt = 1.0 / params.rates.policy_hz
    z0 = np.zeros(8)
    z0[V] = v0
    plant.reset(z0)
    lowlevel.reset()
    mpc, veh, pp = params.mpc, params.vehicle, params.plant
    # the targets' lead as the loop (and the training env's teacher_command) takes them
    lead = pp.target_lead_s if pp.targets == "interpolated" and pp.target_lead_s > 0 else mpc.dt
    replan = max(1, int(round(mpc.dt / dt)))
    zs = [plant.state]
    fell = False
    for k, u in enumerate(u_seq):
        # the loop's targets: a plan from the measured state every MPC step (10 Hz) under u, read
        # `lead` ahead of now (controller.loop: the plan's predicted state, interpolated)
        if k % replan == 0 or np.any(u != u_seq[k - 1]):
            z_plan, k_plan = zs[-1], k
        z_next = discrete_step(z_plan, u, veh, (k - k_plan) * dt + lead, mpc.scheme)
        cmd = body_command(u, z_next, True, params.plant.lean_source, veh.g)
        plant.step(lowlevel.update(cmd, plant), dt)
        zs.append(plant.state)
        if plant.rolled_over:
            fell = True
            break
    return {"z": np.asarray(zs), "u": np.asarray(u_seq[: len(zs) - 1]), "fell": fell}


def sweep(lowlevel, params: Params, sweep_cfg: SweepConfig = SweepConfig(), plant=None) -> dict:
    """Per input: delay [s], gain, RMSE (delivered - commanded) over all speeds, and the traces'
    fall count. A trace that rolls over counts up to the fall."""
    dt = 1.0 / params.rates.policy_hz
    settle = int(round(sweep_cfg.settle_s / dt))
    b = params.mpc.bounds
    out: dict = {}
    for j, name in enumerate(INPUTS):
        pairs, kept, falls = [], [], 0
        for v0 in sweep_cfg.speeds:
            amps = _amplitudes(name, sweep_cfg, params)
            if name == "a_x" and v0 + max(amps) * sweep_cfg.hold_s > b.v_max:
                amps = [-a for a in amps]  # brake first: each +-A pair returns to v0, inside the MPC's bounds
            steps = step_sequence(amps, sweep_cfg.hold_s, dt)
            u_seq = np.zeros((settle + len(steps), 3))
            u_seq[settle:, j] = steps
            tr = run_trace(lowlevel, u_seq, v0, params, plant)
            falls += int(tr["fell"])
            if len(tr["z"]) < settle + 3:
                continue
            d = delivered_of_trace(tr["z"], dt, params)[:, j]  # at samples 1..n-2
            c = tr["u"][: len(d), j].copy()  # u[k] acts over sample k -> k+1, whose centre is k+1/2
            # the MPC's model holds only inside its speed bounds (below v_min the slip angle, and
            # with it the tire moment of eq. psi, is ill-defined): such samples count for nothing
            slow = tr["z"][1:-1, V] < b.v_min
            c[slow], d[slow] = 0.0, 0.0
            pairs.append((c[settle:], d[settle:]))
            kept.append(~slow[settle:])
        if not pairs:
            out[name] = {"delay_s": math.nan, "gain": math.nan, "rmse": math.nan, "falls": falls, "samples": 0,
                         "below_v_min": math.nan}
            continue
        delay, gain = fit_delay_gain(pairs, dt, sweep_cfg.max_delay_s)
        keep = np.concatenate(kept)
        err = np.concatenate([d - c for c, d in pairs])[keep]
        out[name] = {"delay_s": delay, "gain": gain, "rmse": float(np.sqrt(np.mean(err ** 2))) if err.size else math.nan,
                     "falls": falls, "samples": int(err.size), "below_v_min": float(1.0 - keep.mean())}
    return out


def evaluate(policy_path, params: Params = Params(), sweep_cfg: SweepConfig = SweepConfig(),
             baseline: str = "model") -> dict:
    """The sweep for the policy and (baseline "model") the model-based low level, with the
    paper's gains: {"policy": {...}, "model": {...}, "paper": {input: gain}, "sweep": {...}}."""
    from controller.lowlevel.model_based import ModelBasedLowLevel
    from controller.lowlevel.policy import PolicyLowLevel
    from controller.plants.mujoco_go2w import MujocoGo2WPlant

    plant = MujocoGo2WPlant(params)
    out: dict = {"policy_file": str(policy_path)}
    out["policy"] = sweep(PolicyLowLevel(params, plant.geometry, plant.tau_max, policy_path), params, sweep_cfg, plant)
    if baseline == "model":
        out["model"] = sweep(ModelBasedLowLevel(params, plant.geometry, plant.tau_max), params, sweep_cfg, plant)
    d = params.delivery
    out["paper"] = {"a_x": d.a_x, "m_psi": d.m_psi, "m_theta": d.m_theta}
    out["sweep"] = {"speeds": list(sweep_cfg.speeds), "levels": list(sweep_cfg.levels), "hold_s": sweep_cfg.hold_s}
    return out


def _cell(x: float, fmt: str) -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, fmt)


def markdown_table(result: dict) -> str:
    """eval.md: one row per input, the policy and the model-based low level side by side."""
    lows = [k for k in ("policy", "model") if k in result]
    head = ("| input | " + " | ".join(f"{k} gain | {k} delay [s] | {k} RMSE | {k} falls | {k} < v_min" for k in lows)
            + " | paper gain |")
    sep = "|" + "---|" * (1 + 5 * len(lows) + 1)
    rows = [head, sep]
    for name in INPUTS:
        cells = [f"{name} [{UNITS[name]}]"]
        for k in lows:
            r = result[k][name]
            cells += [_cell(r["gain"], ".2f"), _cell(r["delay_s"], ".2f"), _cell(r["rmse"], ".3f"), str(r["falls"]),
                      _cell(100 * r["below_v_min"], ".0f") + " %"]
        cells.append(f"{result['paper'][name]:.2f}")
        rows.append("| " + " | ".join(cells) + " |")
    s = result.get("sweep", {})
    note = (f"\nStep sweep on the MuJoCo plant (500 Hz PD, 50 Hz low level): start speeds {s.get('speeds')} m/s, "
            f"steps of {s.get('levels')} of each input's envelope held {s.get('hold_s')} s; delay by "
            "cross-correlation, gain by least squares through the origin on the delay-aligned signals "
            "(paper sec. MPC Gain Tuning); delivered command from the measured motion through the MPC's model; "
            "RMSE of delivered - commanded; samples below the MPC's v_min left out (share in '< v_min'); "
            "the model-based low level gets the loop's command (lean to theta*, which does not read M_theta).\n")
    return "\n".join(rows) + "\n" + note
