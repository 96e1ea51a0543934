"""Tracks and their racelines.

Reads are open; writes (create, update, delete, raceline jobs) need the operator token
(`Authorization: Bearer <token>`), as runs do. A track with runs is immutable: a PUT that
changes its data answers the new version (another id, `new_version: true`, `parent_id` the
edited track); the edited track keeps its runs, geometry and raceline.

The track designer (/tracks/design) checks a track without storing it (`POST /api/tracks/check`,
open: it writes nothing) and turns files into tracks and back (`POST /api/tracks/import`,
`POST /api/tracks/export.{csv,json}`): the parsing is the server's, the page only sends text."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Query, Request, Response
from fastapi.concurrency import run_in_threadpool

from server.api.deps import AppState, require_operator, state
from server.errors import InvalidInput
from server.services.schemas import (JobOut, JobStarted, RacelineOut, TrackCheck, TrackImported, TrackIn, TrackOut,
                                     TrackSaved)
from server.services.schemas_reports import file_responses

router = APIRouter(prefix="/api", tags=["tracks"])
# Answers keep the services' keys as they are: a field a row lacks is not added as null.
OUT = {"response_model_exclude_unset": True}


def _split(body: TrackIn) -> tuple[str, dict]:
    """(name, track data) of a request body: the data is every other key, as sent."""
    data = body.model_dump(exclude_unset=True)
    name = data.pop("name")
    data.pop("id", None)
    return name, data


@router.post("/tracks", status_code=201, dependencies=[Depends(require_operator)], **OUT)
def create_track(body: TrackIn, st: AppState = Depends(state)) -> TrackOut:
    return st.tracks.create(*_split(body))


@router.post("/tracks/check")
def check_track(body: TrackIn, st: AppState = Depends(state)) -> TrackCheck:
    """Whether POST /api/tracks would store this track, and if not the validator's problem; with
    the outline to draw. Stores nothing (no token needed)."""
    return st.tracks.check(*_split(body))


_TEXT_BODY = {"requestBody": {"required": True, "content": {
    "text/csv": {"schema": {"type": "string"}, "example": "# x_m,y_m,w_tr_right_m,w_tr_left_m\n0,0,0.5,0.5\n"},
    "text/plain": {"schema": {"type": "string"}}}}}


@router.post("/tracks/import", openapi_extra=_TEXT_BODY, **OUT)
async def import_track(request: Request, format: str = Query("csv", description="csv (TUMFTM) or json (ours)"),
                       name: str | None = Query(None, description="the file's name, when the text names none"),
                       st: AppState = Depends(state)) -> TrackImported:
    """A track file's text as a track description to edit, not stored: a TUMFTM CSV becomes a
    control-point track whose width is the mean of both sides (the note says so)."""
    try:
        text = (await request.body()).decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InvalidInput("track file: not UTF-8 text") from None
    return await run_in_threadpool(st.tracks.import_text, text, format, name)


@router.post("/tracks/export.{fmt}", response_class=Response,
             responses=file_responses("TrackFile", ("text/csv", "application/json")))
def export_track(fmt: str, body: TrackIn, st: AppState = Depends(state)) -> Response:
    """A track (stored or not) as a file: json (ours, as tracks/*.json) or csv (TUMFTM's columns;
    a segments track sampled every 0.25 m along its centre line)."""
    filename, text = st.tracks.export_text(*_split(body), fmt)
    media = "text/csv" if fmt == "csv" else "application/json"
    return Response(text, media_type=media, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/tracks", **OUT)
def list_tracks(st: AppState = Depends(state)) -> list[TrackOut]:
    return st.tracks.list()


@router.get("/tracks/{track_id}", **OUT)
def get_track(track_id: int, st: AppState = Depends(state)) -> TrackOut:
    return st.tracks.get(track_id)


@router.put("/tracks/{track_id}", dependencies=[Depends(require_operator)], **OUT)
def update_track(track_id: int, body: TrackIn, st: AppState = Depends(state)) -> TrackSaved:
    return st.tracks.update(track_id, *_split(body))


@router.delete("/tracks/{track_id}", status_code=204, dependencies=[Depends(require_operator)])
def delete_track(track_id: int, st: AppState = Depends(state)) -> None:
    st.tracks.delete(track_id)


@router.post("/tracks/{track_id}/raceline", status_code=202, dependencies=[Depends(require_operator)])
def compute_raceline(track_id: int, st: AppState = Depends(state)) -> JobStarted:
    st.tracks.get(track_id)
    return JobStarted(job_id=st.jobs.submit_raceline(track_id))


@router.get("/tracks/{track_id}/raceline", **OUT)
def get_raceline(track_id: int, st: AppState = Depends(state)) -> RacelineOut:
    st.tracks.get(track_id)
    return st.jobs.racelines.served(track_id)["data"]  # 404 without one, 409 if it does not fit the track


@router.get("/jobs/{job_id}", **OUT)
def get_job(job_id: str, st: AppState = Depends(state)) -> JobOut:
    return st.jobs.get(job_id)
