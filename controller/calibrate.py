"""Calibrate a simulator to the paper's hardware, on roll OFF only.

A small set of plant parameters per plant (CALIBRATED) is fitted so that the simulated roll
OFF run matches the paper's roll OFF row (reference/paper_results.json, the numbers in
PAPER_OFF): mean lap time, peak speed, mean and peak lateral acceleration, mean |CTE|. The
objective is the sum of squared relative errors over those five, on timed laps after an
untimed out-lap (the start never enters a peak). Nelder-Mead on the box scaled to [0, 1]
(points outside are clipped: the search stays inside the stated ranges), a few laps per
evaluation. Roll ON is never driven during the fit; it is driven once afterwards, with the
same parameters, and the report sets every row of both runs against the paper's.

The set, and why: the simulators are far more capable than the robot (issue 12): their laps
are 2-3 s faster, their peak a_y twice the robot's. What the hardware has and they do not is
latency beyond the 50 ms default, a wheel motor speed limit, friction below the model's and
a command delivered below what was asked (the paper's own gains: a_x 0.95, M_psi 0.76). So:
plant.latency_s, the wheel speed cap, tire friction, and the delivery gains (fourwheel: M_psi;
MuJoCo: a_x and M_psi, with mujoco.delivery_gains on). Latency, the cap and friction alone did
not bring MuJoCo near the robot (25 runs: best lap 8.78 s against 11.03).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from controller.jsonsafe import clean
from controller.laps import delta_pct
from controller.loop import run_laps
from controller.params import Params, with_overrides
from controller.raceline.cache import cached_raceline
from controller.registry import make_plant


@dataclass(frozen=True)
class Knob:
    path: str  # dotted params path
    lo: float
    hi: float


CALIBRATED: dict[str, tuple[Knob, ...]] = {
    "fourwheel": (Knob("plant.latency_s", 0.02, 0.30), Knob("fourwheel.wheel_speed_max", 15.0, 30.1),
                  Knob("fourwheel.mu", 0.3, 1.0), Knob("delivery.m_psi", 0.4, 1.0)),
    "mujoco": (Knob("plant.latency_s", 0.02, 0.30), Knob("mujoco.wheel_speed_max", 15.0, 30.1),
               Knob("mujoco.wheel_friction", 0.3, 1.0), Knob("delivery.a_x", 0.2, 1.0), Knob("delivery.m_psi", 0.3, 1.0)),
}
# Settings the fit holds (not fitted): the MuJoCo plant delivers the command at params.delivery
# only with mujoco.delivery_gains on (controller/lowlevel/delivery.py).
FIXED: dict[str, dict] = {"fourwheel": {}, "mujoco": {"mujoco": {"delivery_gains": True}}}
# The paper's roll OFF and roll ON rows (reference/paper_results.json; the yardstick).
PAPER = {
    "mean_lap_time_s": (11.03, 10.32), "fastest_lap_s": (10.96, 10.01), "slowest_lap_s": (11.27, 10.82),
    "mean_speed_mps": (1.46, 1.47), "peak_speed_mps": (2.11, 2.23), "mean_lateral_accel_mps2": (0.794, 0.844),
    "peak_lateral_accel_mps2": (1.64, 1.98), "mean_abs_cte_m": (0.115, 0.111), "peak_abs_cte_m": (0.492, 0.438),
}
FIT_ON = ("mean_lap_time_s", "peak_speed_mps", "mean_lateral_accel_mps2", "peak_lateral_accel_mps2", "mean_abs_cte_m")
FAILED = 100.0  # objective of a run that did not complete its laps


def _overrides(knobs: tuple[Knob, ...], x: np.ndarray) -> dict:
    out: dict = {}
    for k, u in zip(knobs, np.clip(x, 0.0, 1.0)):
        section, name = k.path.split(".")
        out.setdefault(section, {})[name] = float(k.lo + u * (k.hi - k.lo))
    return out


def objective(summary: dict, laps: int) -> float:
    """Sum of squared relative errors to the paper's roll OFF row over FIT_ON."""
    if summary.get("completed_laps", 0) < laps:
        return FAILED
    return float(sum(((summary[m] - PAPER[m][0]) / PAPER[m][0]) ** 2 for m in FIT_ON))


def calibrate(track, plant: str, params: Params, out_dir: Path, evaluations: int = 40, fit_laps: int = 3,
              report_laps: int = 10, progress: Callable[[str], None] | None = None,
              params_on: Params | None = None, start: dict | None = None, start_on: dict | None = None,
              lap_progress: Callable[[str, int], Callable] | None = None) -> dict:
    """Fit CALIBRATED[plant] on roll OFF runs, then drive roll OFF and ON with the result; the
    preset (params TOML), calibration.json and report.md land in out_dir. params_on: the roll ON
    run's parameters where they differ (its own identified MPC model), the fitted plant knobs put
    on them too; the fit never drives roll ON. start, start_on: the override tables params and
    params_on came from, written into the presets (calibrated_PLANT.toml for roll OFF,
    calibrated_PLANT_roll_on.toml where params_on is given) so that each is one --params file.
    lap_progress: (run name, laps) -> on_lap for the two final runs (the CLI's progress lines)."""
    from scipy.optimize import minimize

    if plant not in CALIBRATED:
        raise ValueError(f"calibrate: plant must be one of {', '.join(CALIBRATED)}, got {plant!r}")
    say = progress or (lambda msg: None)
    knobs = CALIBRATED[plant]
    base = with_overrides(with_overrides(params, FIXED[plant]), {"laps": {"out_lap": True}})
    raceline = cached_raceline(track, base)
    history: list[dict] = []

    def drive(p: Params, roll: bool, laps: int, name: str | None = None) -> dict:
        on_lap = lap_progress(name, laps) if name and lap_progress else None
        return run_laps(track, raceline, make_plant(plant, p), p, roll=roll, laps=laps, on_lap=on_lap).summary

    def f(x: np.ndarray) -> float:
        ov = _overrides(knobs, x)
        s = drive(with_overrides(base, ov), False, fit_laps)
        j = objective(s, fit_laps)
        history.append({"overrides": ov, "objective": j, **{m: s.get(m) for m in FIT_ON}})
        best = min(h["objective"] for h in history)
        say(f"[{len(history)}/{evaluations}] objective {j:.4f} (best {best:.4f}) "
            + ", ".join(f"{k.path}={ov[k.path.split('.')[0]][k.path.split('.')[1]]:.3g}" for k in knobs))
        return j

    x0 = np.full(len(knobs), 0.5)
    simplex = np.vstack([x0] + [x0 + 0.3 * np.eye(len(knobs))[i] for i in range(len(knobs))])
    minimize(f, x0, method="Nelder-Mead",
             options={"maxfev": evaluations, "initial_simplex": simplex, "xatol": 0.02, "fatol": 1e-4})
    best = min(history, key=lambda h: h["objective"])
    fitted = with_overrides(base, best["overrides"])
    say(f"fitted; driving {report_laps} laps roll OFF and roll ON with it")
    fitted_on = fitted if params_on is None else with_overrides(
        with_overrides(with_overrides(params_on, FIXED[plant]), {"laps": {"out_lap": True}}), best["overrides"])
    sim = {False: drive(fitted, False, report_laps, "roll OFF"), True: drive(fitted_on, True, report_laps, "roll ON")}
    out_dir.mkdir(parents=True, exist_ok=True)
    preset = out_dir / f"calibrated_{plant}.toml"
    fixed = (FIXED[plant], best["overrides"], {"laps": {"out_lap": True}})
    write_preset(preset, plant, _merged(start or {}, *fixed), best["objective"])
    if params_on is not None:
        write_preset(out_dir / f"calibrated_{plant}_roll_on.toml", plant, _merged(start_on or {}, *fixed),
                     best["objective"])
    rows = []
    for m, (p_off, p_on) in PAPER.items():
        s_off, s_on = sim[False].get(m), sim[True].get(m)
        rows.append({"metric": m, "paper_off": p_off, "sim_off": s_off, "paper_on": p_on, "sim_on": s_on,
                     "paper_delta_pct": delta_pct(p_on, p_off), "sim_delta_pct": delta_pct(s_on, s_off)})
    result = {"plant": plant, "knobs": [k.__dict__ for k in knobs], "fitted": best["overrides"],
              "objective": best["objective"], "evaluations": len(history), "fit_laps": fit_laps,
              "report_laps": report_laps, "completed": {"off": sim[False]["completed_laps"], "on": sim[True]["completed_laps"]},
              "rows": rows, "history": history, "preset": str(preset)}
    (out_dir / "calibration.json").write_text(json.dumps(clean(result), indent=2, allow_nan=False))
    (out_dir / "report.md").write_text(format_report(result) + "\n")
    return result


def _merged(*tables: dict) -> dict:
    out: dict = {}
    for t in tables:
        for section, values in t.items():
            out.setdefault(section, {}).update(values)
    return out


def write_preset(path: Path, plant: str, overrides: dict, objective_value: float) -> Path:
    """The fitted parameters as a `--params` file: only what the fit set (the rest stays the defaults)."""
    import tomli_w

    head = (f"# rollrace calibrate --target paper-off --plant {plant}: fitted on roll OFF only "
            f"(objective {objective_value:.4f}); see controller/calibrate.py\n")
    path.write_text(head + tomli_w.dumps(overrides))
    return path


def format_report(result: dict) -> str:
    fitted = ", ".join(f"{sec}.{k} = {v:.3g}" for sec, d in result["fitted"].items() for k, v in d.items())
    lines = [f"# {result['plant']} calibrated to the paper's roll OFF row",
             "",
             f"Fitted on roll OFF only ({result['evaluations']} runs of {result['fit_laps']} timed laps after an "
             f"out-lap; objective {result['objective']:.4f}, the sum of squared relative errors over "
             f"{', '.join(FIT_ON)}): {fitted}. Then {result['report_laps']} laps roll OFF and roll ON with those "
             f"parameters (completed: {result['completed']['off']} / {result['completed']['on']}).",
             "",
             "| metric | paper OFF | sim OFF | paper ON | sim ON | paper delta % | sim delta % |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rows"]:
        def f(v, d=3):
            return "-" if v is None else f"{v:.{d}f}"
        lines.append(f"| {r['metric']} | {f(r['paper_off'])} | {f(r['sim_off'])} | {f(r['paper_on'])} | {f(r['sim_on'])} "
                     f"| {f(r['paper_delta_pct'], 1)} | {f(r['sim_delta_pct'], 1)} |")
    return "\n".join(lines)
