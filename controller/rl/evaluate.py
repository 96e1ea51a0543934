"""How well a low level delivers the MPC's command: a step sweep on the MuJoCo plant.

For each low level (the policy, the model-based one) and each start speed, the robot drives on
the MuJoCo plant (500 Hz PD, 50 Hz low level) while one input at a time steps through levels
over the operating envelope (0, +A, 0, -A, ... with the others at 0). The delivered command is
read off the measured motion through the MPC's own model and compared with the command as the
paper's sec. "MPC Gain Tuning" does (controller.sysid.delivery: the delay by cross-correlation,
then one gain through the origin fitted by least squares on the delay-aligned signals); next to
it the tracking RMSE. The paper's identified gains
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
from controller.model import V, discrete_step
from controller.params import Params
from controller.sysid.delivery import INPUTS, UNITS, delivered_of_trace, fit_delay_gain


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
