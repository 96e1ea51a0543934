"""Tracks and racelines from the store, the raceline computed (and saved) when it is missing.

One lock per track: a raceline job and a run starting on the same track compute it once.
A stored raceline is reused when it was computed for the same raceline-relevant parameters
(vehicle, speed/acceleration bounds, soft limits, raceline options); otherwise it is
recomputed for the run's parameters and saved as the track's newest raceline.
"""

from __future__ import annotations

import json
import threading
from typing import Any, Callable

from controller.params import Params
from controller.raceline import RacelineError, optimize_raceline, relevant_params
from controller.raceline_io import raceline_from_dict, raceline_to_dict
from controller.track import TrackError, track_from_dict
from controller.track_check import validate_track

from server.services.errors import InvalidInput, NotFound

Progress = Callable[[float, str], None]


def _same(a: Any, b: Any) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


class Racelines:
    def __init__(self, store):
        self.store = store
        self._locks: dict[int, threading.Lock] = {}
        self._guard = threading.Lock()

    def _lock(self, track_id: int) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(track_id, threading.Lock())

    def track_row(self, track_id: int) -> dict:
        row = self.store.get_track(track_id)
        if row is None:
            raise NotFound(f"track {track_id} not found")
        return row

    def track(self, track_id: int, params: Params = Params()):
        """The validated `Track` of a stored track (NotFound, InvalidInput)."""
        row = self.track_row(track_id)
        try:
            trk = track_from_dict(row["data"], name=row["name"])
            validate_track(trk, params.vehicle.robot_width_m)
        except TrackError as exc:
            raise InvalidInput(f"track {track_id}: {exc}") from None
        return trk

    def stored(self, track_id: int, params: Params):
        """The stored raceline of the track if it fits `params`, else None."""
        row = self.store.get_raceline(track_id)
        if row is None:
            return None
        try:
            rl = raceline_from_dict(row["data"], where=f"raceline of track {track_id}")
        except RacelineError:
            return None
        return rl if _same(rl.params, relevant_params(params)) else None

    def ensure(self, track_id: int, params: Params, progress: Progress | None = None, force: bool = False):
        """(track, raceline, computed): the stored raceline, or a new one optimized and saved."""
        trk = self.track(track_id, params)
        with self._lock(track_id):
            rl = None if force else self.stored(track_id, params)
            if rl is not None:
                if progress is not None:
                    progress(1.0, "stored raceline")
                return trk, rl, False
            rl = optimize_raceline(trk, params, progress=progress)
            self.store.save_raceline(track_id, raceline_to_dict(rl), float(rl.lap_time_s))
            return trk, rl, True
