"""What the A/B compare page shows beside controller.laps.compare: whether there is anything to
compare, the runs' event counts, which |LTR| bins are stable enough for the headline, and the
tracks' edges for the maps. Pure: run documents and the comparison in, a dict out."""

from __future__ import annotations

from typing import Any, Mapping

from server.services.lap_compare import track_outline

# A bin's reduction 100 (B - A) / B divides by B's mean |LTR|: at low |a_y| that is a few
# hundredths, and noise of the same size reads as -400 % or +90 %. Below this B mean the
# bin is shown but marked unstable and left out of the headline.
LTR_UNSTABLE_BELOW = 0.1

# Counts of each run's summary (controller.loop.RunLoop.result), in the page's row order.
EVENT_ROWS: tuple[tuple[str, str], ...] = (
    ("off_tracks", "Off-track events"),
    ("deadline_misses", "MPC deadline misses"),
    ("solve_failures", "MPC solve failures"),
    ("lift_offs", "Wheel lift-offs"),
    ("rollovers", "Rollovers"),
)


def _count(summary: Mapping[str, Any], key: str) -> int | None:
    v = summary.get(key)
    return int(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None


def compare_view(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any], cmp: Mapping[str, Any]) -> dict:
    """Keys added to GET /api/compare (cmp itself is left as it is: reports read it)."""
    empty = [f"run {d['meta']['run_id']} ({side})" for side, d in (("A", doc_a), ("B", doc_b))
             if not cmp[side.lower()]["completed_laps"]]
    nothing = (f"{' and '.join(empty)} completed no lap: nothing to compare (lap times and metrics need "
               "completed laps)") if empty else None
    sa, sb = doc_a.get("summary") or {}, doc_b.get("summary") or {}
    events = {key: {"label": label, "b": _count(sb, key), "a": _count(sa, key)} for key, label in EVENT_ROWS}
    stable = []
    for b in cmp["ltr_bins"]:
        b["unstable"] = not b["ltr_b"] >= LTR_UNSTABLE_BELOW
        if not b["unstable"] and b["reduction_pct"] is not None:
            stable.append(b["reduction_pct"])
    return {
        "nothing_to_compare": nothing,
        "events": events,
        # The headline: the largest reduction over the bins with enough samples in both runs
        # whose B mean |LTR| is at least LTR_UNSTABLE_BELOW.
        "ltr_headline_pct": max(stable) if stable and not nothing else None,
        "ltr_unstable_below": LTR_UNSTABLE_BELOW,
        "track_outline": {"a": track_outline(doc_a["track"]), "b": track_outline(doc_b["track"])},
    }
