"""What both report formats (html.py, pdf.py) say about a run and a comparison, as plain values:
one cell's text, the run's facts in their order, its metrics, a side's column head, the
results rows in the paper's order, the LTR kind in short. No markup here: each format lays
these out its own way.
"""

from __future__ import annotations

from typing import Any, Mapping

from controller.laps import METRIC_LABELS, LapsError, summarize
from server.reports import _doc
from server.reports.figures import RunView


def cell_text(v: Any) -> str:
    """A value as a table cell shows it: '-' for none, ON/OFF for a switch, 6 digits for a float."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "ON" if v else "OFF"
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def meta_pairs(doc: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """(label, value) of the run's facts (ids, track, plant, clock, solver counts, version), in order."""
    m = _doc.meta(doc)
    s = doc.get("summary") or {}
    solve = s.get("mpc_solve_ms") or {}
    pairs = [
        ("Run id", _doc.run_id(doc)), ("Label", _doc.label(doc)), ("Track", m.get("track")),
        ("Track length [m]", m.get("track_length_m")), ("Plant", m.get("plant")), ("Roll control", _doc.roll_name(m.get("roll"))),
        ("Roll model", m.get("roll_model")), ("Seed", m.get("seed")), ("Clock", m.get("clock")), ("Status", m.get("status") or s.get("status")),
        ("Raceline lap time [s]", m.get("raceline_lap_time_s")), ("Simulated time [s]", s.get("sim_time_s")),
        ("MPC solves", s.get("solves")),
        ("MPC solve median / p99 / max [ms]", " / ".join(_doc.fnum(solve.get(k), 2) for k in ("median", "p99", "max")) if solve else None),
        ("Deadline misses / solve failures", f"{s.get('deadline_misses', '-')} / {s.get('solve_failures', '-')}"),
        ("Lift-offs / rollovers / off-track", f"{s.get('lift_offs', '-')} / {s.get('rollovers', '-')} / {s.get('off_tracks', '-')}"),
        ("Code version", m.get("code_version")), ("Created", _doc.human_time(m.get("created_at"))),
    ]
    return pairs


def run_metrics(doc: Mapping[str, Any], view: RunView) -> dict[str, Any]:
    """The paper's metrics of the run, recomputed from its samples like compare() does."""
    try:
        return summarize(view.cols, _doc.laps(doc, view.cols["t"]))
    except LapsError:
        return dict(doc.get("summary") or {})


def side_head(side: Mapping[str, Any], tag: str) -> str:
    """A comparison side's column head: "Roll ON (B)", or its label when roll is not its difference."""
    roll = side.get("roll")
    return f"Roll {_doc.roll_name(roll)} ({tag})" if isinstance(roll, bool) else f"{side.get('label', tag)} ({tag})"


def results_rows(cmp: Mapping[str, Any]) -> list[tuple[str, str, Any, Any, Any]]:
    """(key, label, B, A, Delta %) in the paper's row order, straight from compare()'s metrics."""
    return [(k, METRIC_LABELS.get(k, k), m["b"], m["a"], m["delta_pct"]) for k, m in cmp["metrics"].items()]


def short_kind(cmp: Mapping[str, Any]) -> str:
    """The comparison's LTR kind in a few words ("contact LTR", "mixed LTR kinds")."""
    kind = cmp.get("ltr_kind")
    return f"{kind} LTR" if kind != "mixed" else "mixed LTR kinds"
