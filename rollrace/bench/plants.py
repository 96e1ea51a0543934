"""Closed-loop speed per plant (MPC + low level + physics), as a real-time factor.

Real-time factor = simulated seconds / wall seconds of `run_laps` in lockstep. The bicycle
plant's factor is measured in the same run as the baseline, so the ratio shows what the
heavier physics costs on this machine.
"""

from __future__ import annotations

import time

from controller.loop import run_laps
from controller.mpc.solver import MPC
from controller.params import Params
from controller.registry import make_plant

GOALS = {"fourwheel": 20.0, "mujoco": 2.0}


def bench_plants(track, raceline, params: Params = Params(), plants=("bicycle", "fourwheel", "mujoco"),
                 laps: int = 1, robot_model: str | None = None) -> dict:
    mpc = MPC(params, roll=True)  # built once: its build is not part of the closed loop
    out = {}
    for name in plants:
        try:
            plant = make_plant(name, params, robot_model=robot_model if name == "mujoco" else None)
        except (ImportError, ValueError) as exc:
            out[name] = {"error": str(exc)}
            continue
        t0 = time.perf_counter()
        res = run_laps(track, raceline, plant, params, roll=True, laps=laps, mpc=mpc)
        wall = time.perf_counter() - t0
        sim = res.summary["sim_time_s"]
        out[name] = {"real_time_factor": sim / wall, "sim_time_s": sim, "wall_time_s": wall,
                     "status": res.status, "completed_laps": res.summary["completed_laps"],
                     "goal": GOALS.get(name)}
    base = out.get("bicycle", {}).get("real_time_factor")
    for name, r in out.items():
        if base and "real_time_factor" in r:
            r["vs_bicycle"] = r["real_time_factor"] / base
    return out
