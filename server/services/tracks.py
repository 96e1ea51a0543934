"""Tracks as the API and the track editor write them: one gate, one new-version rule.

A track is stored only if the robot can race it (`checked_track`, the same gate for the API and
the editor). A track with runs is immutable: new data for it is stored as a new version (another
id, `parent_id` the edited track; the store's rule), and `update` says so with `new_version`, so
neither caller compares ids itself."""

from __future__ import annotations

from typing import Any

from server.errors import InvalidInput, NotFound
from server.services.racelines import checked_track


class TrackService:
    """The tracks of one Store. `robot_width_m`: the width the geometry gate checks against
    (None: the vehicle parameters' width, the API's)."""

    def __init__(self, store, robot_width_m: float | None = None):
        self.store = store
        self.robot_width_m = robot_width_m

    def list(self) -> list[dict[str, Any]]:
        return self.store.list_tracks()

    def find(self, track_id: int) -> dict[str, Any] | None:
        return self.store.get_track(track_id)

    def get(self, track_id: int) -> dict[str, Any]:
        track = self.store.get_track(track_id)
        if track is None:
            raise NotFound(f"track {track_id} not found")
        return track

    def checked(self, name: Any, data: Any) -> tuple[str, dict[str, Any]]:
        """(name, data) to store, or InvalidInput with the track validator's message."""
        if not isinstance(name, str) or not name.strip():
            raise InvalidInput("track: 'name' must be a non-empty string")
        if not isinstance(data, dict):
            raise InvalidInput("track: the data must be a JSON object")
        checked_track(data, name.strip(), self.robot_width_m)
        return name.strip(), data

    def create(self, name: Any, data: Any) -> dict[str, Any]:
        name, data = self.checked(name, data)
        return self.store.create_track(name, data)

    def update(self, track_id: int, name: Any, data: Any) -> dict[str, Any]:
        """The stored row with `new_version`: True when the track had runs and its new data
        became another track (the returned row's id is then that one's)."""
        self.get(track_id)
        name, data = self.checked(name, data)
        row = self.store.update_track(track_id, name, data)
        if row is None:  # deleted meanwhile
            raise NotFound(f"track {track_id} not found")
        return {**row, "new_version": row["id"] != track_id}

    def delete(self, track_id: int) -> None:
        """Conflict (409) when the track has runs."""
        self.get(track_id)
        self.store.delete_track(track_id)

    def raceline(self, track_id: int) -> dict[str, Any] | None:
        """The stored raceline row of a track, whether or not it still fits it."""
        return self.store.get_raceline(track_id)
