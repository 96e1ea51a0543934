"""Tracks and their racelines.

Reads are open; writes (create, update, delete, raceline jobs) need the operator token
(`Authorization: Bearer <token>`), as runs do. A track with runs is immutable: a PUT that
changes its data answers the new version (another id, `new_version: true`, `parent_id` the
edited track); the edited track keeps its runs, geometry and raceline."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body, Depends, HTTPException

from server.api.deps import AppState, require_operator, state
from server.services.tracks import TrackService

router = APIRouter(prefix="/api", tags=["tracks"])


def tracks_of(st: AppState) -> TrackService:
    return TrackService(st.store)


def _split(body: Any) -> tuple[Any, dict]:
    """(name, track data) of a request body, or 422."""
    if not isinstance(body, dict):
        raise HTTPException(422, "track: the body must be a JSON object")
    data = dict(body)
    name = data.pop("name", None)
    data.pop("id", None)
    return name, data


@router.post("/tracks", status_code=201, dependencies=[Depends(require_operator)])
def create_track(body: Any = Body(...), st: AppState = Depends(state)) -> dict:
    return tracks_of(st).create(*_split(body))


@router.get("/tracks")
def list_tracks(st: AppState = Depends(state)) -> list[dict]:
    return tracks_of(st).list()


@router.get("/tracks/{track_id}")
def get_track(track_id: int, st: AppState = Depends(state)) -> dict:
    return tracks_of(st).get(track_id)


@router.put("/tracks/{track_id}", dependencies=[Depends(require_operator)])
def update_track(track_id: int, body: Any = Body(...), st: AppState = Depends(state)) -> dict:
    tracks = tracks_of(st)
    tracks.get(track_id)  # 404 before the body's 422
    return tracks.update(track_id, *_split(body))


@router.delete("/tracks/{track_id}", status_code=204, dependencies=[Depends(require_operator)])
def delete_track(track_id: int, st: AppState = Depends(state)) -> None:
    tracks_of(st).delete(track_id)


@router.post("/tracks/{track_id}/raceline", status_code=202, dependencies=[Depends(require_operator)])
def compute_raceline(track_id: int, st: AppState = Depends(state)) -> dict:
    tracks_of(st).get(track_id)
    return {"job_id": st.jobs.submit_raceline(track_id)}


@router.get("/tracks/{track_id}/raceline")
def get_raceline(track_id: int, st: AppState = Depends(state)) -> dict:
    tracks_of(st).get(track_id)
    return st.jobs.racelines.served(track_id)["data"]  # 404 without one, 409 if it does not fit the track


@router.get("/jobs/{job_id}")
def get_job(job_id: str, st: AppState = Depends(state)) -> dict:
    return st.jobs.get(job_id)
