"""The two LTRs of a run, named: the paper's formula and the contact forces.

formula: eq. (ltr) from the run's own measured a_y and roll theta, with the h, w and g of the
runs' parameters (the paper's table unless overridden): what the paper computes. Every plant
has it. A pair compares like with like: where the two runs' h, w or g differ (each configuration
with its own identified model), both are computed with the paper's table and the result says so.
contact: (left - right) / total of the measured wheel loads: what a plant with contact forces
(fourwheel, MuJoCo, the robot's foot force sensors) measures. The two differ where the body is
not the formula's rigid box: the Go2-W's CG height and wheel track are not the table's (2h/w
~1.78 against 1.45), its legs move, its tires deflect.

The telemetry's `ltr` column is the contact LTR where wheel loads exist and the formula
elsewhere; this module puts both side by side for a roll ON / roll OFF pair.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from controller.laps import delta_pct, in_laps, ltr_bins, timed_run
from controller.model import ltr
from controller.params import LapParams, Params, with_overrides
from controller.telemetry import WHEEL_COLUMNS

KINDS = ("formula", "contact")


def _params_of(meta: Mapping[str, Any]) -> Params:
    raw = meta.get("params")
    if isinstance(raw, Mapping) and isinstance(raw.get("vehicle"), Mapping):
        return with_overrides(Params(), {"vehicle": dict(raw["vehicle"])})
    return Params()


def wheel_loads(samples: Mapping[str, Any]) -> tuple[np.ndarray, ...] | None:
    """The four wheel-load columns (FR, FL, RR, RL) as floats, or None unless all four are there
    and numbers in every sample (a JSON null, NaN on its way to JSON, is no load)."""
    cols = []
    for c in WHEEL_COLUMNS:
        col = samples.get(c) if isinstance(samples, Mapping) else None
        if col is None:
            return None
        try:
            x = (col.astype(float) if isinstance(col, np.ndarray)
                 else np.asarray([np.nan if v is None else v for v in col], dtype=float))
        except (TypeError, ValueError):
            return None
        if x.ndim != 1 or not x.size or not np.all(np.isfinite(x)):
            return None
        cols.append(x)
    return tuple(cols)


def headline_kind(doc: Mapping[str, Any]) -> str:
    """The kind of a run's telemetry `ltr` column: "contact" where it has wheel loads, else "formula"."""
    samples = doc.get("samples") if isinstance(doc, Mapping) else None
    return "contact" if isinstance(samples, Mapping) and wheel_loads(samples) is not None else "formula"


def ltr_series(samples: Mapping[str, np.ndarray], params: Params) -> dict[str, np.ndarray]:
    """{"formula": ..., "contact": ...} per sample; "contact" only where all four wheel loads are
    numbers in every sample."""
    out = {"formula": np.asarray(ltr(np.asarray(samples["a_y"]), np.asarray(samples["theta"]), params.vehicle), float)}
    loads = wheel_loads(samples)
    if loads is not None:
        fr, fl, rr, rl = loads
        total = fr + fl + rr + rl
        out["contact"] = np.where(total > 0, ((fr + rr) - (fl + rl)) / np.where(total > 0, total, 1.0), 0.0)
    return out


def two_ltrs(run_a: Mapping[str, Any], run_b: Mapping[str, Any], lap_params: LapParams = LapParams()) -> dict:
    """Per kind present in both runs: mean and peak |LTR| over the timed laps (A, B, delta %) and
    the matched-a_y bins with their best reduction; None for a kind one of the runs lacks."""
    timed = []
    for run, name in ((run_a, "A"), (run_b, "B")):
        samples, laps, _, meta = timed_run(run, name)
        if "theta" not in samples:
            samples["theta"] = np.zeros_like(samples["a_y"])
        timed.append((samples, laps, _params_of(meta)))
    geoms = {(p.vehicle.h, p.vehicle.w, p.vehicle.g) for _, _, p in timed}
    same = len(geoms) == 1
    formula_params = timed[0][2] if same else Params()
    runs = [(samples, laps, ltr_series(samples, formula_params)) for samples, laps, _ in timed]
    v = formula_params.vehicle
    out: dict[str, Any] = {"formula_geometry": {"h": v.h, "w": v.w, "source": "the runs' parameters" if same else
                                                "the paper's table (the two runs' h, w differ)"}}
    for kind in KINDS:
        if any(kind not in series for _, _, series in runs):
            out[kind] = None
            continue
        stats, views = {}, []
        for side, (samples, laps, series) in zip("ab", runs):
            mask = in_laps(len(series[kind]), laps)
            x = np.abs(series[kind][mask] if mask.any() else series[kind])
            stats[side] = (float(np.mean(x)), float(np.max(x)))
            views.append((dict(samples, ltr=series[kind]), laps or None))
        bins = ltr_bins(views[0][0], views[1][0], lap_params.ltr_bin_width, lap_params.ltr_bin_min_samples,
                        views[0][1], views[1][1])
        cuts = [b["reduction_pct"] for b in bins if b["reduction_pct"] is not None]
        out[kind] = {
            "mean_abs_ltr": {"a": stats["a"][0], "b": stats["b"][0], "delta_pct": delta_pct(stats["a"][0], stats["b"][0])},
            "peak_abs_ltr": {"a": stats["a"][1], "b": stats["b"][1], "delta_pct": delta_pct(stats["a"][1], stats["b"][1])},
            "ltr_bins": bins,
            "ltr_reduction_max_pct": max(cuts) if cuts else None,
        }
    return out


def format_two_ltrs(result: Mapping[str, Any]) -> str:
    """A short table: per LTR kind, mean and peak |LTR| (B, A, delta) and the best matched-a_y cut."""
    lines = ["LTR by kind (formula: eq. ltr from measured a_y and roll; contact: from wheel loads)",
             f"{'LTR':<8}  {'mean |LTR| B':>12}  {'mean |LTR| A':>12}  {'Delta %':>8}  {'peak B':>7}  {'peak A':>7}  "
             f"{'best cut':>8}"]
    geom = result.get("formula_geometry")
    if geom:
        lines[0] += f"; formula with h {geom['h']:.3f} m, w {geom['w']:.3f} m: {geom['source']}"
    for kind in KINDS:
        r = result.get(kind)
        if r is None:
            lines.append(f"{kind:<8}  (not measured by this plant)")
            continue
        m, p, cut = r["mean_abs_ltr"], r["peak_abs_ltr"], r["ltr_reduction_max_pct"]
        delta = "-" if m["delta_pct"] is None else f"{m['delta_pct']:+.1f}%"
        lines.append(f"{kind:<8}  {m['b']:>12.3f}  {m['a']:>12.3f}  {delta:>8}  {p['b']:>7.3f}  {p['a']:>7.3f}  "
                     f"{'-' if cut is None else f'{cut:.1f}%':>8}")
    return "\n".join(lines)
