"""The reads the web UI's live view, replay and track editor make: tracks, racelines, runs and a
run's samples, through one object instead of the Store.

`Reads(store)` answers rows as the store keeps them (dicts, None where there is no such row);
the web UI holds a `Reads` and never the Store, so what it may read is this list.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

Row = dict[str, Any]


class Reads:
    def __init__(self, store) -> None:
        self._store = store

    def list_tracks(self) -> list[Row]:
        """Every stored track, by name then id."""
        return self._store.list_tracks()

    def get_track(self, track_id: int) -> Row | None:
        return self._store.get_track(track_id)

    def get_raceline(self, track_id: int) -> Row | None:
        """The track's stored raceline ({"id", "track_id", "data", "lap_time_s", ...}), or None."""
        return self._store.get_raceline(track_id)

    def list_runs(self, limit: int | None = None) -> list[Row]:
        """The newest runs first."""
        return self._store.list_runs(limit=limit)

    def get_run(self, run_id: int) -> Row | None:
        return self._store.get_run(run_id)

    def get_samples(self, run_id: int, columns: Sequence[str]) -> dict[str, list]:
        """A run's telemetry as columns (lists) ordered by lap and t, every lap."""
        return self._store.get_samples(run_id, columns=columns)
