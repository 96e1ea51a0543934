"""Comparisons and downloadable reports."""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import Response

from server.api import compare_laps
from server.api.deps import AppState, state
from server.services import heavy
from server.services.schemas_reports import (COMPARE_REPORT_MEDIA, COMPARE_REPORT_RESPONSES, RUN_REPORT_MEDIA,
                                             RUN_REPORT_RESPONSES, Comparison, file_responses)

router = APIRouter(prefix="/api", tags=["reports"])
router.include_router(compare_laps.router)  # GET /api/compare/laps: any laps against a reference


@router.get("/compare", response_model_exclude_unset=True)
async def compare_runs(a: int, b: int, st: AppState = Depends(state)) -> Comparison:
    """A = candidate (roll ON), B = baseline (roll OFF): the paper's table and LTR bins, and both
    LTRs by kind (`ltr_kinds`: formula and contact, None for a kind a run lacks); `ltr_kind` (and
    `a.ltr_kind`, `b.ltr_kind`) names the kind of the headline |LTR| numbers. For the page:
    `nothing_to_compare` (why, when a run completed no lap), `events` (off-track, deadline
    misses... of each run's summary), each bin's `unstable` and `ltr_headline_pct` (the largest
    reduction over the stable bins), `track_outline` (edges and start of each run's track).
    Computed in a worker process (server.services.heavy): 429 when the workers are busy."""
    return await st.heavy.run(heavy.comparison, a, b)


def _attachment(data: bytes, media_type: str, filename: str) -> Response:
    return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/runs/{run_id}/report.{fmt}", response_class=Response, responses=RUN_REPORT_RESPONSES)
async def run_report(run_id: int, fmt: str, st: AppState = Depends(state)) -> Response:
    """The run's report (csv, html, parquet, pdf, rrd, mcap), built in a worker process; 409 for a
    run without samples, 429 when the workers are busy."""
    if fmt not in RUN_REPORT_MEDIA:
        raise HTTPException(404, f"unknown report format '{fmt}' (available: {', '.join(sorted(RUN_REPORT_MEDIA))})")
    return _attachment(*await st.heavy.run(heavy.run_report, run_id, fmt))


@router.get("/compare/report.{fmt}", response_class=Response, responses=COMPARE_REPORT_RESPONSES)
async def compare_report(fmt: str, a: int, b: int, st: AppState = Depends(state)) -> Response:
    if fmt not in COMPARE_REPORT_MEDIA:
        raise HTTPException(404, f"unknown comparison report format '{fmt}' (available: "
                                 f"{', '.join(sorted(COMPARE_REPORT_MEDIA))})")
    return _attachment(*await st.heavy.run(heavy.comparison_report, a, b, fmt))


@router.get("/foxglove/layout.json", response_class=Response,
            responses=file_responses("FoxgloveLayout", ("application/json",)))
async def foxglove_layout() -> Response:
    """The Foxglove layout for the run recordings (report.mcap) and `rollrace serve --foxglove`'s
    live stream: import it in Foxglove (Layouts, Import from file). The file shipped in the package."""
    from server.services.foxglove_live import layout_json

    return _attachment(layout_json(), "application/json", "rollrace-foxglove-layout.json")
