"""Both LTRs of a comparison, named (controller.ltr_kinds), for the compare API, page and reports.

compare()'s headline |LTR| numbers (the Mean/Peak |LTR| rows, the matched-a_y bins and their best
cut) come from the telemetry's `ltr` column, which is the contact LTR where a run has wheel loads
and the formula elsewhere; `with_ltr_kinds` says which, per run and for the pair, beside both
kinds computed from the same samples.
"""

from __future__ import annotations

from typing import Any, Mapping

from controller.jsonsafe import clean
from controller.ltr_kinds import KINDS, headline_kind, two_ltrs
from server.reports.ltr_bins import ltr_headline

KIND_NOTES = {
    "formula": "eq. ltr from the measured a_y and roll theta, with the run's h and w",
    "contact": "from the four measured wheel loads",
}
NOT_MEASURED = "not measured by this plant"


def with_ltr_kinds(doc_a: Mapping[str, Any], doc_b: Mapping[str, Any], cmp: Mapping[str, Any]) -> dict[str, Any]:
    """cmp plus `ltr_kinds` (two_ltrs, JSON-safe), `a.ltr_kind` / `b.ltr_kind` and `ltr_kind` (the
    headline's kind: the runs' common one, or "mixed" when one run's is contact and the other's the
    formula). A cmp that already has them (the server's) is returned as it is.

    Raises controller.laps.LapsError or controller.params.ParamsError (a ValueError) as two_ltrs does."""
    if "ltr_kinds" in cmp and "ltr_kind" in cmp:
        return dict(cmp)
    ka, kb = headline_kind(doc_a), headline_kind(doc_b)
    out = dict(cmp)
    out["ltr_kinds"] = clean(two_ltrs(doc_a, doc_b))
    out["a"] = dict(cmp.get("a") or {}, ltr_kind=ka)
    out["b"] = dict(cmp.get("b") or {}, ltr_kind=kb)
    out["ltr_kind"] = ka if ka == kb else "mixed"
    return out


def headline_text(cmp: Mapping[str, Any]) -> str:
    """A sentence saying what the headline |LTR| numbers are."""
    kind = cmp.get("ltr_kind")
    if kind in KINDS:
        return f"The |LTR| rows and the matched |a_y| bins are the {kind} LTR ({KIND_NOTES[kind]})."
    a, b = (cmp.get(s) or {} for s in ("a", "b"))
    return (f"The |LTR| rows and the matched |a_y| bins mix kinds: A's is the {a.get('ltr_kind', '?')} LTR, "
            f"B's the {b.get('ltr_kind', '?')} LTR (not like for like; the formula row of 'LTR by kind' is).")


def missing_note(cmp: Mapping[str, Any], kind: str) -> str:
    """Why a kind has no numbers: neither run's plant measures it, or (then named) one run's does not."""
    lacking = [(tag, cmp.get(s) or {}) for tag, s in (("A", "a"), ("B", "b")) if (cmp.get(s) or {}).get("ltr_kind") != kind]
    if len(lacking) == 1:
        tag, side = lacking[0]
        return f"not measured by {tag}'s plant ({side.get('plant', '?')})"
    return NOT_MEASURED


def kind_rows(cmp: Mapping[str, Any]) -> list[dict[str, Any]]:
    """One row per LTR kind, in KINDS order: {kind, note, headline, measured, mean/peak (a, b,
    delta_pct), best_cut_pct (server.reports.ltr_bins' rule)}; a kind a run lacks has measured
    False and `missing` says why."""
    kinds = cmp.get("ltr_kinds") or {}
    rows = []
    for kind in KINDS:
        r = kinds.get(kind)
        note, geom = KIND_NOTES[kind], kinds.get("formula_geometry")
        if kind == "formula" and geom:
            note += f" (h {geom['h']:.3f} m, w {geom['w']:.3f} m: {geom['source']})"
        row = {"kind": kind, "note": note, "headline": cmp.get("ltr_kind") == kind, "measured": r is not None}
        if r is None:
            row["missing"] = missing_note(cmp, kind)
        else:
            # the best cut by the headline's rule (unstable low-|a_y| bins left out) where the bins came along
            cut = ltr_headline(r["ltr_bins"])["best_pct"] if "ltr_bins" in r else r["ltr_reduction_max_pct"]
            row |= {"mean": r["mean_abs_ltr"], "peak": r["peak_abs_ltr"], "best_cut_pct": cut}
        rows.append(row)
    return rows


def ltr_columns(meta: Mapping[str, Any], cols: Mapping[str, Any]) -> dict[str, Any]:
    """Both LTRs of one run per sample, as columns `ltr_formula` and `ltr_contact` (the latter only
    with all four wheel loads): controller.ltr_kinds.ltr_series with the run's own h, w and g (the
    paper's table where its parameters do not say or do not parse). {} without a_y and theta."""
    from controller.ltr_kinds import ltr_series
    from controller.params import Params, with_overrides

    if "a_y" not in cols or "theta" not in cols:
        return {}
    raw = meta.get("params") if isinstance(meta, Mapping) else None
    vehicle = raw.get("vehicle") if isinstance(raw, Mapping) else None
    try:
        params = with_overrides(Params(), {"vehicle": dict(vehicle)}) if isinstance(vehicle, Mapping) else Params()
    except ValueError:
        params = Params()
    return {f"ltr_{kind}": series for kind, series in ltr_series(cols, params).items()}
