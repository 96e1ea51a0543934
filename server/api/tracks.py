"""Tracks and their racelines.

Reads are open; writes (create, update, delete, raceline jobs) need the operator token
(`Authorization: Bearer <token>`), as runs do. A track with runs is immutable: a PUT that
changes its data answers the new version (another id, `new_version: true`, `parent_id` the
edited track); the edited track keeps its runs, geometry and raceline."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Body, Depends, HTTPException

from server.api.deps import AppState, require_operator, state
from server.services.racelines import checked_track

router = APIRouter(prefix="/api", tags=["tracks"])


def _validated(body: Any) -> tuple[str, dict]:
    """(name, track data) of a request body, or 422 with the track validator's message."""
    if not isinstance(body, dict):
        raise HTTPException(422, "track: the body must be a JSON object")
    data = dict(body)
    name = data.pop("name", None)
    if not isinstance(name, str) or not name.strip():
        raise HTTPException(422, "track: 'name' must be a non-empty string")
    data.pop("id", None)
    checked_track(data, name.strip())
    return name.strip(), data


def _get(st: AppState, track_id: int) -> dict:
    track = st.store.get_track(track_id)
    if track is None:
        raise HTTPException(404, f"track {track_id} not found")
    return track


@router.post("/tracks", status_code=201, dependencies=[Depends(require_operator)])
def create_track(body: Any = Body(...), st: AppState = Depends(state)) -> dict:
    name, data = _validated(body)
    return st.store.create_track(name, data)


@router.get("/tracks")
def list_tracks(st: AppState = Depends(state)) -> list[dict]:
    return st.store.list_tracks()


@router.get("/tracks/{track_id}")
def get_track(track_id: int, st: AppState = Depends(state)) -> dict:
    return _get(st, track_id)


@router.put("/tracks/{track_id}", dependencies=[Depends(require_operator)])
def update_track(track_id: int, body: Any = Body(...), st: AppState = Depends(state)) -> dict:
    _get(st, track_id)
    name, data = _validated(body)
    out = st.store.update_track(track_id, name, data)
    if out is None:
        raise HTTPException(404, f"track {track_id} not found")
    # A track with runs is not changed: its edit is a new track (the store's rule).
    return {**out, "new_version": out["id"] != track_id}


@router.delete("/tracks/{track_id}", status_code=204, dependencies=[Depends(require_operator)])
def delete_track(track_id: int, st: AppState = Depends(state)) -> None:
    _get(st, track_id)
    st.store.delete_track(track_id)


@router.post("/tracks/{track_id}/raceline", status_code=202, dependencies=[Depends(require_operator)])
def compute_raceline(track_id: int, st: AppState = Depends(state)) -> dict:
    _get(st, track_id)
    return {"job_id": st.jobs.submit_raceline(track_id)}


@router.get("/tracks/{track_id}/raceline")
def get_raceline(track_id: int, st: AppState = Depends(state)) -> dict:
    _get(st, track_id)
    return st.jobs.racelines.served(track_id)["data"]  # 404 without one, 409 if it does not fit the track


@router.get("/jobs/{job_id}")
def get_job(job_id: str, st: AppState = Depends(state)) -> dict:
    return st.jobs.get(job_id)
