"""Runs: start, stop, e-stop, their laps and samples; notes, tags, delete; the list in pages."""

from __future__ import annotations

from urllib.parse import urlencode

from fastapi import APIRouter, Depends, HTTPException, Query, Request, Response

from controller.registry import lowlevel_choices
from controller.run_inputs import limits
from server.api.deps import OFFSET_MAX, AppState, require_operator, state
from server.api.read_cache import cache_key
from server.errors import Conflict
from server.services import heavy
from server.services.estop import estop_everything
from server.services.run_manager import ACTIVE_STATUSES, RUN_STATUSES
from server.services.schemas import Estopped
from server.services.schemas_runs import (Delivery, LapOut, Limits, RunDeleted, RunIn, RunOut, RunPatch,
                                          RunStatus, RunStatusName, Samples)

router = APIRouter(prefix="/api", tags=["runs"])
# Answers keep the services' keys as they are: a field a row lacks is not added as null.
OUT = {"response_model_exclude_unset": True}


PAGE_DEFAULT, PAGE_MAX = 50, 500


@router.post("/runs", status_code=202, dependencies=[Depends(require_operator)], **OUT)
def start_run(body: RunIn, st: AppState = Depends(state)) -> RunOut:
    # The run builder (controller.run_build, through the manager) merges the choices into params.
    return st.manager.start(body.track_id, body.plant, body.roll, body.laps, v_max=body.v_max, seed=body.seed,
                            params=body.params, realtime=body.realtime, notes=body.notes, ros2=body.ros2,
                            lowlevel=body.lowlevel, policy=body.policy, onboard=body.onboard, mocap=body.mocap)


@router.get("/limits", **OUT)
def get_limits() -> Limits:
    """What a run may ask for (laps, v_max, seed, low level and shipped policies) and the run
    statuses: the forms' ranges and choices."""
    return {**limits(), **lowlevel_choices(), "run_statuses": list(RUN_STATUSES)}


@router.post("/runs/{run_id}/stop", dependencies=[Depends(require_operator)], **OUT)
def stop_run(run_id: int, st: AppState = Depends(state)) -> RunOut:
    st.runs.get(run_id)
    return st.manager.stop(run_id)


@router.post("/estop")
async def estop(request: Request, st: AppState = Depends(state)) -> Estopped:
    """Emergency stop: every run (and every study's driver) is signalled at once, on the event
    loop, before anything else: no thread pool to queue behind, no database, no wait. The
    records are written afterwards by the run manager's writer. No token unless the server was
    started with ROLLRACE_ESTOP_REQUIRES_TOKEN=1 (docs/safety.md)."""
    if st.settings.estop_requires_token:
        require_operator(request)
    client = request.client
    origin = (f"{client.host}:{client.port}" if client else "?") + \
        f" ({request.headers.get('user-agent', 'no user agent')[:120]})"
    return estop_everything(st.manager, st.studies, origin)


@router.get("/runs", response_model=list[RunOut])
async def list_runs(request: Request, track_id: int | None = None, plant: str | None = None,
                    roll: bool | None = None, status: RunStatusName | None = None,
                    tag: list[str] = Query([], description="runs having every one of these tags (repeatable)"),
                    limit: int = Query(PAGE_DEFAULT, ge=1, le=PAGE_MAX), offset: int = Query(0, ge=0, le=OFFSET_MAX),
                    st: AppState = Depends(state)) -> Response:
    """One page of runs, newest first; `X-Total-Count` says how many match the filters, and a
    `Link: <...>; rel="next"` header points to the next page while there is one."""
    runs = st.runs
    filters = {"track_id": track_id, "plant": plant, "roll": roll, "status": status, "tags": tag}
    generation = runs.generation  # both entries: every write of this server
    page = await st.read_cache.respond(cache_key(request), generation,
                                       lambda: runs.list(limit=limit, offset=offset, **filters))
    # The count is cached apart, by the filters alone (repeated tags included): every page of
    # one listing shares it. Its key starts without "/", so it is never a request's path.
    shown = [(k, v) for k, v in request.query_params.multi_items() if k not in ("limit", "offset")]
    counted = await st.read_cache.respond(f"count:{request.scope['path']}?{urlencode(shown)}", generation,
                                          lambda: runs.count(**filters))
    total = int(counted.body)
    page.headers["X-Total-Count"] = str(total)
    if offset + limit < total:
        nxt = [*shown, ("limit", str(limit)), ("offset", str(offset + limit))]
        page.headers["Link"] = f'<{request.scope["path"]}?{urlencode(nxt)}>; rel="next"'
    return page


@router.get("/runs/{run_id}", **OUT)
def get_run(run_id: int, st: AppState = Depends(state)) -> RunStatus:
    st.runs.get(run_id)
    return st.manager.status(run_id)


@router.patch("/runs/{run_id}", dependencies=[Depends(require_operator)], **OUT)
def patch_run(run_id: int, body: RunPatch, st: AppState = Depends(state)) -> RunOut:
    """Edit a run's notes and/or tags (any status: a live run's notes too)."""
    if body.notes is None and body.tags is None:
        raise HTTPException(422, "nothing to change: give notes and/or tags")
    return st.runs.update(run_id, notes=body.notes, tags=body.tags)


@router.delete("/runs/{run_id}", dependencies=[Depends(require_operator)])
def delete_run(run_id: int, st: AppState = Depends(state)) -> RunDeleted:
    """Delete a finished run with its laps, samples and tags (one transaction); 409 while it
    is live: queued, running, or stopping (its process not yet ended and its records written)."""
    run = st.runs.get(run_id)
    if run_id in st.manager.active_ids() or run_id in st.manager.processes():
        if run["status"] in ACTIVE_STATUSES:
            raise Conflict(f"run {run_id} is {run['status']}; stop it first, then delete it")
        raise Conflict(f"run {run_id} is stopping; wait until it has ended, then delete it")
    try:
        deleted = st.runs.delete(run_id)
    except Conflict:
        raise Conflict(f"run {run_id} is live (queued or running); stop it first, then delete it") from None
    if not deleted:  # gone meanwhile
        raise HTTPException(404, f"run {run_id} not found")
    return RunDeleted(deleted=run_id)


# The run service raises NotFound (-> 404) for an unknown run: one query per read, not two.
@router.get("/runs/{run_id}/laps", response_model=list[LapOut])
async def get_laps(request: Request, run_id: int, out_lap: bool = False, st: AppState = Depends(state)) -> Response:
    """Timed laps; ?out_lap=true puts the run's untimed out-lap (lap 0) first when it has one."""
    runs = st.runs
    return await st.read_cache.respond(cache_key(request), lambda: runs.run_generation(run_id),
                                       lambda: runs.laps(run_id, out_lap=out_lap))


@router.get("/runs/{run_id}/samples", response_model=Samples)
async def get_samples(request: Request, run_id: int, lap: int | None = Query(None, ge=0),
                      st: AppState = Depends(state)) -> Response:
    """All samples, or one lap's (lap 0: the out-lap, or the samples outside every lap)."""
    runs = st.runs
    return await st.read_cache.respond(cache_key(request), lambda: runs.run_generation(run_id),
                                       lambda: runs.samples(run_id, lap=lap))


@router.get("/runs/{run_id}/delivery", response_model=Delivery)
async def get_delivery(request: Request, run_id: int, st: AppState = Depends(state)) -> Response:
    """The run's delivered command identified from its own telemetry (rollrace identify): per
    input gain, delay and their 95 % bootstrap intervals; the paper's gains beside them. The
    bootstrap takes ~0.3 s for a 10-lap run, in a worker process (server.services.heavy): kept
    until the run's samples change; 429 when the workers are busy."""
    runs = st.runs
    return await st.read_cache.respond(cache_key(request), lambda: runs.run_generation(run_id),
                                       afetch=lambda: st.heavy.run(heavy.delivery, run_id))
