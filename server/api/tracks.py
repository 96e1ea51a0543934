"""Tracks and their racelines.

Reads are open; writes (create, update, delete, raceline jobs) need the operator token
(`Authorization: Bearer <token>`), as runs do. A track with runs is immutable: a PUT that
changes its data answers the new version (another id, `new_version: true`, `parent_id` the
edited track); the edited track keeps its runs, geometry and raceline."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from server.api.deps import AppState, require_operator, state
from server.services.schemas import JobOut, JobStarted, RacelineOut, TrackIn, TrackOut, TrackSaved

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
