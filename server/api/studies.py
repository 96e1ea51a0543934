"""Studies: start one from a spec (operator token), list them, one study's progress and rows, its
result table as Parquet."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from server.api.deps import OFFSET_MAX, AppState, require_operator, state
from server.services import heavy
from server.services.schemas_reports import PARQUET_RESPONSES
from server.services.schemas_studies import StudyOut, StudyPage

router = APIRouter(prefix="/api", tags=["studies"])

# The body is read raw (JSON or TOML), so OpenAPI is told what it takes (StudySpec: server.app
# adds the model to the schema's components).
_SPEC_BODY = {"requestBody": {"required": True, "content": {
    "application/json": {"schema": {"$ref": "#/components/schemas/StudySpec"},
                         "example": {"name": "vmax", "track": "L-track", "plants": ["bicycle"], "roll": ["on", "off"],
                                     "laps": 1, "seeds": [0], "axes": {"mpc.bounds.v_max": [2.5, 3.0]}}},
    "application/toml": {"schema": {"type": "string"}},
    "text/plain": {"schema": {"type": "string"}}}}}


@router.post("/studies", status_code=202, dependencies=[Depends(require_operator)], openapi_extra=_SPEC_BODY,
             response_model_exclude_unset=True)
async def start_study(request: Request, st: AppState = Depends(state)) -> StudyOut:
    """Check the spec (422 with one line), open the study and start its driver (503 when this
    server cannot run studies); the study with its progress. `track`: a stored track's id or
    name, or a file under tracks/. The same spec again resumes the study."""
    body = await request.body()
    return await run_in_threadpool(st.studies.start, body, request.headers.get("content-type", ""))


@router.get("/studies", response_model_exclude_unset=True)
def list_studies(limit: int = Query(50, ge=1, le=500), offset: int = Query(0, ge=0, le=OFFSET_MAX),
                 st: AppState = Depends(state)) -> StudyPage:
    """Studies, newest first: {"items", "total", "limit", "offset"}."""
    return st.studies.list(limit, offset)


@router.get("/studies/{study_id}", response_model_exclude_unset=True)
def get_study(study_id: int = Path(..., ge=1, le=2**63 - 1), rows: bool = True,
              st: AppState = Depends(state)) -> StudyOut:
    """The study: spec, status, progress (done / failed / total), its driver as this server
    knows it, and one result row per run (axes' values, roll, plant, seed, status, metrics,
    run_id); ?rows=false leaves the rows out (for polling progress)."""
    return st.studies.detail(study_id, rows=rows)


@router.get("/studies/{study_id}/results.parquet", response_class=Response, responses=PARQUET_RESPONSES)
async def study_parquet(study_id: int = Path(..., ge=1, le=2**63 - 1), st: AppState = Depends(state)) -> Response:
    """The study's result table, one row per run of every session (the file `rollrace study`
    writes: axes' values, roll, plant, seed, status, metrics), built in a worker process
    (server.services.heavy); 404 for an unknown study, 429 with Retry-After when the workers are busy."""
    data, media_type, filename = await st.heavy.run(heavy.study_parquet, study_id)
    return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})
