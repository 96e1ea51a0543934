"""GET /api/compare/laps: any laps of any runs against one reference lap (the N-lap page)."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query, Request, Response

from server.api.deps import AppState, state
from server.api.read_cache import cache_key
from server.errors import InvalidInput
from server.services import heavy
from server.services.schemas_reports import LapsComparison
from server.services.lap_compare import MAX_RUNS, checked_expression, parse_picks, parse_runs

router = APIRouter(tags=["reports"])  # included by server.api.compare under its /api prefix


@router.get("/compare/laps", response_model=LapsComparison)
async def get_compare_laps(
    request: Request,
    laps: str = Query("", description="picked laps, RUN:LAP,RUN:LAP (none: the fastest lap of each run)"),
    runs: str = Query("", description="more runs, RUN,RUN: their laps listed, histogram and theoretical best"),
    ref: str | None = Query(None, description="the reference lap RUN:LAP, one of the picks (default: the fastest)"),
    channel: str = Query("v", description="channel or channel-math expression of the traces"),
    hist: str = Query("abs(ltr)", description="channel or expression of the histograms"),
    sectors: int = Query(3, ge=2, le=12),
    points: int = Query(500, ge=50, le=2000),
    bins: int = Query(30, ge=5, le=100),
    st: AppState = Depends(state),
) -> Response:
    """Traces of `channel` per picked lap and their delta time to the reference against
    distance (normalised to the reference lap's length when track lengths differ), the lap
    table with sector times, the theoretical best lap (of the picks and of each run), the
    histograms of `hist` per run, and each track's edges for the maps. Cached per write
    generation of the runs it reads; computed in a worker process (server.services.heavy: up to
    20 whole runs' samples re-segmented), 429 with Retry-After when the workers are busy."""
    picks = parse_picks(laps)
    ref_pick = parse_picks(ref, "ref") if ref else []
    if len(ref_pick) > 1:
        raise InvalidInput("ref: one lap, RUN:LAP")
    ids = parse_runs(runs)
    ids += [r for r in dict.fromkeys(r for r, _ in picks) if r not in ids]  # each run once
    if not ids:
        raise InvalidInput("no runs to compare: give laps=RUN:LAP,... or runs=RUN,...")
    if len(ids) > MAX_RUNS:
        raise InvalidInput(f"at most {MAX_RUNS} runs at once, got {len(ids)}")
    channel, hist = checked_expression("channel", channel), checked_expression("hist", hist)
    runs = st.runs
    ref_lap = ref_pick[0] if ref_pick else None
    return await st.read_cache.respond(
        cache_key(request), lambda: sum(runs.run_generation(r) for r in ids),
        afetch=lambda: st.heavy.run(heavy.laps_comparison, ids, picks, ref_lap, channel, hist, sectors, points, bins))
