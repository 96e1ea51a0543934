"""Which matched-|a_y| bins may make the |LTR| headline: one rule for the reports and the compare page.

The headline "max mean |LTR| reduction at matched |a_y|" is the best single bin of
controller.laps.ltr_bins, reduction = 100 (B - A) / B with B the baseline (roll OFF). In the low
|a_y| bins B's mean |LTR| is close to zero, so a tiny difference divided by it swings to e.g.
-770 %; those bins say nothing about roll control and must not make (or hide) the headline.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

# B's mean |LTR| below this: the reduction's denominator is noise (0.05 = 5 % of a lift-off).
MIN_BASELINE_LTR = 0.05
# Fewer samples than this in either run (0.4 s at 50 Hz): the bin's mean is one instant, not a
# level; LapParams.ltr_bin_min_samples' default, so compare()'s own bins all pass it.
MIN_BIN_SAMPLES = 20


def unstable_reason(b: Mapping[str, Any], min_ltr_b: float = MIN_BASELINE_LTR,
                    min_samples: int = MIN_BIN_SAMPLES) -> str | None:
    """Why bin `b` (a controller.laps.ltr_bins row) is left out of the headline, or None if it counts."""
    ltr_b, red = b.get("ltr_b"), b.get("reduction_pct")
    if ltr_b is None or not math.isfinite(float(ltr_b)) or red is None or not math.isfinite(float(red)):
        return "no reduction"
    if float(ltr_b) < min_ltr_b:
        return f"B's mean |LTR| under {min_ltr_b:g}"
    n = min(int(b.get("n_a") or 0), int(b.get("n_b") or 0))
    if n < min_samples:
        return f"under {min_samples} samples"
    return None


def ltr_headline(bins: Sequence[Mapping[str, Any]], min_ltr_b: float = MIN_BASELINE_LTR,
                 min_samples: int = MIN_BIN_SAMPLES) -> dict[str, Any]:
    """The |LTR| headline of matched-|a_y| bins with the unstable ones excluded.

    bins: controller.laps.ltr_bins rows (ay_lo, ay_hi, n_a, n_b, ltr_a, ltr_b, reduction_pct).
    A bin is stable when B's mean |LTR| is at least `min_ltr_b` and both runs have at least
    `min_samples` samples in it. Returns {"bins": each bin plus "stable" (bool) and "excluded"
    (the reason, None when stable), "best_pct": the largest reduction of the stable bins (None
    when none is stable), "best_bin": that bin (or None), "n_stable", "min_ltr_b", "min_samples"}.
    Pure: nothing is read or changed outside its arguments.
    """
    rows = []
    for b in bins:
        why = unstable_reason(b, min_ltr_b, min_samples)
        rows.append(dict(b, stable=why is None, excluded=why))
    stable = [r for r in rows if r["stable"]]
    best = max(stable, key=lambda r: float(r["reduction_pct"])) if stable else None
    return {"bins": rows, "best_pct": None if best is None else float(best["reduction_pct"]), "best_bin": best,
            "n_stable": len(stable), "min_ltr_b": min_ltr_b, "min_samples": min_samples}


def in_headline(row: Mapping[str, Any]) -> str:
    """The "In headline" cell of a row of ltr_headline's bins: yes, or no and why."""
    return "yes" if row["stable"] else f"no: {row['excluded']}"


def headline_note(h: Mapping[str, Any]) -> str:
    """One sentence saying what the headline is and which bins it leaves out, and why."""
    left_out = len(h["bins"]) - h["n_stable"]
    return (f"The headline is the largest reduction of a single |a_y| bin, reduction = 100 (B - A) / B. "
            f"Bins where B's mean |LTR| is under {h['min_ltr_b']:g} or either run has fewer than "
            f"{h['min_samples']} samples are left out ({left_out} of {len(h['bins'])} here, marked in the table): "
            f"at low |a_y| B's |LTR| is near zero, so dividing by it turns noise into swings like -700 %.")


__all__ = ["MIN_BASELINE_LTR", "MIN_BIN_SAMPLES", "headline_note", "in_headline", "ltr_headline", "unstable_reason"]
