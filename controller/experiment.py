"""Experiments of the paper's kind: roll ON vs OFF on a plant, and a speed-limit sweep.

Each writes what it measured to a directory (run files, tables, figures) and returns a
summary dict; the CLI only formats it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from controller.laps import compare, format_compare
from controller.loop import RunResult, run_laps
from controller.ltr_kinds import format_two_ltrs, headline_kind, two_ltrs
from controller.mpc.roll_off import BASELINES, roll_off_params
from controller.params import Params, with_v_max
from controller.registry import make_plant
from controller.plots import ltr_vs_lateral_accel
from controller.raceline.cache import cached_raceline
from controller.runfile import run_document, write_run

Progress = Callable[[str], None]
# (run name, laps) -> the run's on_lap callback: the CLI shows each lap as it completes
LapProgress = Callable[[str, int], Callable]


@dataclass(frozen=True)
class PlantSpec:
    name: str
    robot_model: str | None = None
    seed: int = 0


def _drive(track, raceline, spec: PlantSpec, params: Params, roll: bool, laps: int,
           lap_progress: LapProgress | None = None, name: str = "") -> tuple[RunResult, dict]:
    plant = make_plant(spec.name, params, seed=spec.seed, robot_model=spec.robot_model)
    on_lap = lap_progress(name or f"roll {'ON' if roll else 'OFF'}", laps) if lap_progress else None
    res = run_laps(track, raceline, plant, params, roll=roll, laps=laps, seed=spec.seed, on_lap=on_lap)
    doc = run_document(res, track=track, raceline=raceline, plant=spec.name, roll=roll, seed=spec.seed,
                       params=params, clock="lockstep", roll_model=getattr(plant, "roll_model", None))
    doc["meta"]["robot_model"] = spec.robot_model
    return res, doc


BASELINE_NOTE = {
    "paper": "roll OFF = the paper's baseline (M_theta = 0, every roll ON cost kept)",
    "fair": ("roll OFF = the fair baseline (no theta* term, a soft |LTR| bound instead: "
             "controller/mpc/roll_off.py)"),
}


def paper_table(track, spec: PlantSpec, params: Params, laps: int, out_dir: Path,
                progress: Progress | None = None, baseline: str = "paper", params_off: Params | None = None,
                lap_progress: LapProgress | None = None) -> dict:
    """Roll OFF and roll ON, `laps` laps each; the runs, the table and the LTR figure in out_dir.

    baseline: "paper", "fair" or "both" (controller.mpc.roll_off): with both, two roll OFF runs
    and two tables against the same roll ON run; `compare` is the paper baseline's, `compares`
    has each. params_off: the roll OFF runs' parameters where they differ (a model identified on
    roll OFF maneuvers: rollrace identify --model); the raceline is params' for both.
    lap_progress: (run name, laps) -> that run's on_lap callback (the CLI's progress lines)."""
    wanted = BASELINES if baseline == "both" else (baseline,)
    roll_off = {b: roll_off_params(params_off or params, b) for b in wanted}  # refuses an unknown baseline first
    out_dir.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    rl = cached_raceline(track, params)
    offs = {}
    for b in wanted:
        say(f"{spec.name}: {laps} laps roll OFF" + ("" if b == "paper" else f" ({b} baseline)"))
        _, doc = _drive(track, rl, spec, roll_off[b], False, laps, lap_progress,
                        "roll OFF" + ("" if b == "paper" else f" ({b})"))
        doc["meta"]["baseline"] = b
        if b != "paper":
            doc["meta"]["label"] = f"roll OFF, {b} ({spec.name})"
        write_run(doc, out_dir / ("run_roll_off.json" if b == "paper" else f"run_roll_off_{b}.json"))
        offs[b] = doc
    say(f"{spec.name}: {laps} laps roll ON")
    _, on = _drive(track, rl, spec, params, True, laps, lap_progress)
    write_run(on, out_dir / "run_roll_on.json")
    compares, texts, figs = {}, [], []
    for b, off in offs.items():
        cmp = compare(on, off, params.laps)
        cmp["baseline"] = b
        cmp["ltr_kinds"] = two_ltrs(on, off, params.laps)  # the paper's formula and the contact forces, named
        compares[b] = cmp
        suffix = "" if b == wanted[0] else f"_{b}"
        texts.append((f"Baseline: {BASELINE_NOTE[b]}\n" if len(wanted) > 1 or b != "paper" else "")
                     + format_compare(cmp) + "\n\n" + format_two_ltrs(cmp["ltr_kinds"]))
        (out_dir / f"compare{suffix}.json").write_text(json.dumps(cmp, indent=2, allow_nan=False))
        ka, kb = headline_kind(on), headline_kind(off)
        figs += ltr_vs_lateral_accel([("roll ON", on["samples"]), (off["meta"]["label"].split(" (")[0], off["samples"])],
                                     cmp["ltr_bins"], out_dir / f"ltr_vs_ay{suffix}", ka if ka == kb else "mixed")
    text = "\n\n".join(texts)
    (out_dir / "table.txt").write_text(text + "\n")
    first = compares[wanted[0]]
    return {"compare": first, "compares": compares, "table": text, "figures": [str(f) for f in figs],
            "status": {"on": on["meta"]["status"], **{("off" if b == "paper" else f"off_{b}"): d["meta"]["status"]
                                                       for b, d in offs.items()}},
            "raceline_lap_time_s": rl.lap_time_s}


def _clean_run(doc: dict, laps: int) -> bool:
    s = doc["summary"]
    # the definition: every lap, no lift-off, no rollover (off-track moments are reported
    # beside it: the raceline grazes the L-track's edge at one apex, so every run has some)
    return s["completed_laps"] >= laps and s["lift_offs"] == 0 and s["rollovers"] == 0


def speed_sweep(track, spec: PlantSpec, params: Params, vmaxes: list[float], laps: int, out_dir: Path,
                progress: Progress | None = None, lap_progress: LapProgress | None = None) -> dict:
    """For roll ON and OFF, the highest v_max at which `laps` laps finish clean: no lift-off, no
    rollover (off-track moments are counted in each row).

    Each v_max gets its own raceline (the bound changes the optimum). Runs are summarized,
    not kept (their samples would be large): out_dir/sweep.json holds every row.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda msg: None)
    rows = []
    best = {"on": None, "off": None}
    for vmax in vmaxes:
        p = with_v_max(params, vmax)
        rl = cached_raceline(track, p)
        for roll in (True, False):
            key = "on" if roll else "off"
            say(f"v_max {vmax:.2f} m/s, roll {key.upper()}")
            _, doc = _drive(track, rl, spec, p, roll, laps, lap_progress, f"v_max {vmax:.2f}, roll {key.upper()}")
            s = doc["summary"]
            clean = _clean_run(doc, laps)
            rows.append({"v_max": vmax, "roll": key, "clean": clean, "completed_laps": s["completed_laps"],
                         "lift_offs": s["lift_offs"], "rollovers": s["rollovers"], "off_tracks": s["off_tracks"],
                         "status": doc["meta"]["status"],
                         "mean_lap_time_s": s["mean_lap_time_s"], "fastest_lap_s": s["fastest_lap_s"],
                         "peak_lateral_accel_mps2": s["peak_lateral_accel_mps2"], "peak_abs_ltr": s["peak_abs_ltr"],
                         "mean_abs_ltr": s["mean_abs_ltr"], "raceline_lap_time_s": rl.lap_time_s})
            if clean and (best[key] is None or vmax > best[key]):
                best[key] = vmax
    result = {"plant": spec.name, "laps": laps, "v_maxes": vmaxes, "highest_clean_v_max": best, "rows": rows}
    (out_dir / "sweep.json").write_text(json.dumps(result, indent=2, allow_nan=False))
    return result


def format_sweep(result: dict) -> str:
    head = (f"{'v_max':>6} {'roll':>4} {'laps':>4} {'lift-offs':>9} {'rollovers':>9} {'off-track':>9} "
            f"{'best lap':>8} {'peak a_y':>8} {'peak LTR':>8}  clean")
    lines = [f"Speed-limit sweep on {result['plant']} ({result['laps']} laps per run)", head]
    for r in result["rows"]:
        lap = "-" if r["fastest_lap_s"] is None else f"{r['fastest_lap_s']:.2f}"
        ay = "-" if r["peak_lateral_accel_mps2"] is None else f"{r['peak_lateral_accel_mps2']:.2f}"
        ltr = "-" if r["peak_abs_ltr"] is None else f"{r['peak_abs_ltr']:.2f}"
        lines.append(f"{r['v_max']:>6.2f} {r['roll']:>4} {r['completed_laps']:>4} {r['lift_offs']:>9} {r['rollovers']:>9} "
                     f"{r['off_tracks']:>9} "
                     f"{lap:>8} {ay:>8} {ltr:>8}  {'yes' if r['clean'] else 'no'}")
    b = result["highest_clean_v_max"]
    fmt = lambda v: "none" if v is None else f"{v:.2f} m/s"  # noqa: E731
    lines.append(f"Highest clean v_max: roll ON {fmt(b['on'])}, roll OFF {fmt(b['off'])}")
    return "\n".join(lines)
