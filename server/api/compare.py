"""Comparisons and downloadable reports."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import Response

from controller.laps import LapsError, compare
from controller.params import ParamsError
from server.api import compare_laps
from server.api.deps import AppState, state
from server.api.documents import run_document
from server.services.compare_view import compare_view

router = APIRouter(prefix="/api", tags=["reports"])
router.include_router(compare_laps.router)  # GET /api/compare/laps: any laps against a reference


def _doc(st: AppState, run_id: int) -> dict:
    run = st.store.get_run(run_id)
    if run is None:
        raise HTTPException(404, f"run {run_id} not found")
    return run_document(st.store, run)


def _compare(st: AppState, a: int, b: int) -> tuple[dict, dict, dict]:
    # Imported here as the report routes do: the reports package brings matplotlib.
    from server.reports.ltr_kinds import with_ltr_kinds

    da, db = _doc(st, a), _doc(st, b)
    try:
        return da, db, with_ltr_kinds(da, db, compare(da, db))
    except (LapsError, ParamsError) as exc:
        raise HTTPException(422, f"cannot compare runs {a} and {b}: {exc}") from None


@router.get("/compare")
def compare_runs(a: int, b: int, st: AppState = Depends(state)) -> dict:
    """A = candidate (roll ON), B = baseline (roll OFF): the paper's table and LTR bins, and both
    LTRs by kind (`ltr_kinds`: formula and contact, None for a kind a run lacks); `ltr_kind` (and
    `a.ltr_kind`, `b.ltr_kind`) names the kind of the headline |LTR| numbers. For the page:
    `nothing_to_compare` (why, when a run completed no lap), `events` (off-track, deadline
    misses... of each run's summary), each bin's `unstable` and `ltr_headline_pct` (the largest
    reduction over the stable bins), `track_outline` (edges and start of each run's track)."""
    da, db, cmp = _compare(st, a, b)
    return cmp | compare_view(da, db, cmp)


@router.get("/runs/{run_id}/report.{fmt}")
def run_report(run_id: int, fmt: str, st: AppState = Depends(state)) -> Response:
    from server.reports import REPORT_FORMATS, build_run_report

    if fmt not in REPORT_FORMATS:
        raise HTTPException(404, f"unknown report format '{fmt}' (available: {', '.join(sorted(REPORT_FORMATS))})")
    doc = _doc(st, run_id)
    if not doc["samples"]:
        why = doc["meta"]["status"] + (f": {doc['summary'].get('error')}" if doc["summary"].get("error") else "")
        raise HTTPException(409, f"run {run_id} has no samples ({why}): it ended before it drove, so there is no "
                                 f"report of it; its parameters and status are at GET /api/runs/{run_id}")
    data, media_type, filename = build_run_report(doc, fmt)
    return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/compare/report.{fmt}")
def compare_report(fmt: str, a: int, b: int, st: AppState = Depends(state)) -> Response:
    from server.reports import build_compare_report

    if fmt not in ("html", "pdf"):
        raise HTTPException(404, f"unknown comparison report format '{fmt}' (available: html, pdf)")
    da, db, cmp = _compare(st, a, b)
    data, media_type, filename = build_compare_report(da, db, cmp, fmt)
    return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})

