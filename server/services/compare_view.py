"""What the A/B compare page shows beside controller.laps.compare: whether there is anything to
compare, the runs' event counts, which |LTR| bins are stable enough for the headline, and the
tracks' edges for the maps. Pure: run documents and the comparison in, a dict out."""

from __future__ import annotations

from typing import Any, Mapping

from server.services.lap_compare import track_outline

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
    # The reports' rule (one for every view): a bin's reduction 100 (B - A) / B divides by B's
    # mean |LTR|, a few hundredths at low |a_y|, where noise reads as -400 %; such bins are
    # shown, marked unstable, and left out of the headline.
    from server.reports.ltr_bins import headline_note, ltr_headline

    h = ltr_headline(cmp["ltr_bins"])
    for b, row in zip(cmp["ltr_bins"], h["bins"]):
        b["unstable"], b["unstable_reason"] = not row["stable"], row["excluded"]
    return {
        "nothing_to_compare": nothing,
        "events": events,
        # the largest reduction over the stable bins (enough samples, B's |LTR| not tiny)
        "ltr_headline_pct": None if nothing else h["best_pct"],
        "ltr_headline_note": headline_note(h),
        "ltr_unstable_below": h["min_ltr_b"],
        "ltr_stable_min_samples": h["min_samples"],
        "track_outline": {"a": track_outline(doc_a["track"]), "b": track_outline(doc_b["track"])},
    }
