"""Tracks as the API and the track editor write them: one gate, one new-version rule.

A track is stored only if the robot can race it (`checked_track`, the same gate for the API and
the editor). A track with runs is immutable: new data for it is stored as a new version (another
id, `parent_id` the edited track; the store's rule), and `update` says so with `new_version`, so
neither caller compares ids itself.

The track designer's page also checks a track without storing it (`check`: the same gate, its
problem as an answer, with the outline to draw) and turns text into tracks and back
(`import_text`, `export_text`: controller.track.exchange, TUMFTM CSV and our JSON)."""

from __future__ import annotations

import re
from typing import Any

from controller.track.check import validate_track
from controller.track.exchange import export_csv, export_json, import_csv, import_json, outline, problem_spots
from controller.track.geometry import TrackError, track_from_dict

from server.errors import InvalidInput, NotFound
from server.services.racelines import checked_track

FORMATS = ("csv", "json")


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
        name, data = self._named(name, data)
        checked_track(data, name, self.robot_width_m)
        return name, data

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

    def check(self, name: Any, data: Any) -> dict[str, Any]:
        """Whether `create` would store this track, without storing it: {"ok", "problem" (the
        gate's message, None when ok), "length_m", "outline" (centre line and boundaries, when
        the track can be built at all), "spots" ([x, y] of the places the problem names)}."""
        answer: dict[str, Any] = {"ok": False, "problem": None, "length_m": None, "outline": None, "spots": []}
        try:
            name, _ = self._named(name, data)
            track = track_from_dict(data, name=name)
        except (InvalidInput, TrackError) as exc:
            return {**answer, "problem": str(exc)}
        answer.update(length_m=float(track.length_m), outline=outline(track))
        try:
            validate_track(track, self.robot_width_m)
        except TrackError as exc:
            return {**answer, "problem": str(exc), "spots": problem_spots(track, str(exc))}
        return {**answer, "ok": True}

    def import_text(self, text: str, fmt: str, name: str | None = None) -> dict[str, Any]:
        """{"name", "data", "note"} of a track file's text (TUMFTM CSV or our JSON), not stored:
        the designer edits it first. `name`: the file's, when the text names none."""
        fmt = _format(fmt)
        where = f"{name or 'the file'} ({fmt.upper()})"
        try:
            if fmt == "csv":
                data, note = import_csv(text, where)
                found = None
            else:
                found, data = import_json(text, where)
                kind = "segments" if "segments" in data else "control points"
                note = f"{len(data.get('segments') or data.get('points'))} {kind}"
        except TrackError as exc:
            raise InvalidInput(str(exc)) from None
        return {"name": found or (name or "imported track").strip() or "imported track", "data": data, "note": note}

    def export_text(self, name: Any, data: Any, fmt: str) -> tuple[str, str]:
        """(file name, text) of a track, stored or not, as TUMFTM CSV or our JSON."""
        fmt = _format(fmt)
        name, data = self._named(name, data)
        try:
            text = export_csv(data) if fmt == "csv" else export_json(name, data)
        except TrackError as exc:
            raise InvalidInput(str(exc)) from None
        return f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', name).strip('_') or 'track'}.{fmt}", text

    @staticmethod
    def _named(name: Any, data: Any) -> tuple[str, dict]:
        if not isinstance(name, str) or not name.strip():
            raise InvalidInput("track: 'name' must be a non-empty string")
        if not isinstance(data, dict):
            raise InvalidInput("track: the data must be a JSON object")
        return name.strip(), data


def _format(fmt: str) -> str:
    if fmt not in FORMATS:
        raise InvalidInput(f"track file format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    return fmt
