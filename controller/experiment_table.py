"""The fidelity table: `paper-table` outputs of several plants or MPC models side by side with
the paper's hardware row (issue 12's "done means"): per output, roll OFF with the paper's
baseline, roll OFF with the fair one (where it was driven) and roll ON; the mean lap, the peak
lateral acceleration over the timed laps, both LTRs and the best matched-a_y cut that roll ON
achieves against each baseline. Everything is recomputed from the run files, not read from
their stored summaries."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from controller.calibrate import PAPER
from controller.laps import LapsError, compare
from controller.ltr_kinds import two_ltrs

RUNS = (("roll OFF (paper baseline)", "run_roll_off.json"), ("roll OFF (fair baseline)", "run_roll_off_fair.json"))
PAPER_LTR_CUT_PCT = 44.0  # "roll ON reduced mean LTR by up to 44 %" at matched a_y (the paper's formula)


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise LapsError(f"{path}: not a run file ({exc})") from None


def output_rows(name: str, out_dir: Path) -> list[dict]:
    """The rows of one paper-table output folder (run_roll_on.json and one or both roll OFF runs)."""
    on_path = out_dir / "run_roll_on.json"
    if not on_path.is_file():
        raise LapsError(f"{out_dir}: no run_roll_on.json (the output of rollrace experiment paper-table)")
    on = _read(on_path)
    rows, on_row = [], None
    for label, fname in RUNS:
        if not (out_dir / fname).is_file():
            continue
        off = _read(out_dir / fname)
        cmp, kinds = compare(on, off), two_ltrs(on, off)
        m = cmp["metrics"]

        def side(s: str) -> dict:
            out = {"laps": cmp[s]["completed_laps"], "mean_lap_s": m["mean_lap_time_s"][s],
                   "peak_a_y": m["peak_lateral_accel_mps2"][s]}
            for kind in ("formula", "contact"):
                k = kinds.get(kind)
                out[f"ltr_{kind}"] = None if k is None else k["mean_abs_ltr"][s]
            return out

        rows.append({"output": name, "run": label, **side("b"),
                     **{f"cut_{kind}": (kinds[kind] or {}).get("ltr_reduction_max_pct") for kind in ("formula", "contact")}})
        on_row = on_row or {"output": name, "run": "roll ON", **side("a"), "cut_formula": None, "cut_contact": None}
    if on_row is None:
        raise LapsError(f"{out_dir}: no roll OFF run (run_roll_off.json, run_roll_off_fair.json) beside the roll ON one")
    return rows + [on_row]


def paper_rows() -> list[dict]:
    """The paper's hardware rows: laps, mean lap and peak a_y; the LTR cut as the paper states it."""
    return [{"output": "paper (hardware)", "run": "roll OFF", "laps": 10, "mean_lap_s": PAPER["mean_lap_time_s"][0],
             "peak_a_y": PAPER["peak_lateral_accel_mps2"][0], "ltr_formula": None, "ltr_contact": None,
             "cut_formula": PAPER_LTR_CUT_PCT, "cut_contact": None},
            {"output": "paper (hardware)", "run": "roll ON", "laps": 10, "mean_lap_s": PAPER["mean_lap_time_s"][1],
             "peak_a_y": PAPER["peak_lateral_accel_mps2"][1], "ltr_formula": None, "ltr_contact": None,
             "cut_formula": None, "cut_contact": None}]


def fidelity_table(outputs: Sequence[tuple[str, Path]], with_paper: bool = True) -> list[dict]:
    rows = [r for name, d in outputs for r in output_rows(name, d)]
    return rows + (paper_rows() if with_paper else [])


def format_table(rows: Sequence[dict]) -> str:
    """Markdown. The cut columns sit on the roll OFF rows: roll ON's best matched-a_y cut against it."""
    def f(x, d=2, unit=""):
        return "-" if x is None else f"{x:.{d}f}{unit}"

    lines = ["| output | run | laps | mean lap [s] | peak a_y [m/s^2] | mean \\|LTR\\| formula | mean \\|LTR\\| contact "
             "| best cut, formula | best cut, contact |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['output']} | {r['run']} | {r['laps']} | {f(r['mean_lap_s'])} | {f(r['peak_a_y'])} | "
                     f"{f(r['ltr_formula'], 3)} | {f(r['ltr_contact'], 3)} | {f(r['cut_formula'], 1, ' %')} | "
                     f"{f(r['cut_contact'], 1, ' %')} |")
    return "\n".join(lines)
