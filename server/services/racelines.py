"""Tracks and racelines from the store, the raceline computed (and saved) when it is missing.

One lock per track: a raceline job and a run starting on the same track compute it once.
A stored raceline is reused when it was computed for the same raceline-relevant parameters
(vehicle, speed/acceleration bounds, soft limits, raceline options); otherwise it is
recomputed for the run's parameters and saved as the track's newest raceline.

A stored raceline is used (for a run, a job or a reader) only if it fits its track: a raceline
saved here records `track_key`, the hash of the track's sampled geometry; one without it (saved
by other means) must lie on the track and go all the way round. One that does not fit is
recomputed for runs and jobs, and not served (409) to readers.
"""

from __future__ import annotations

import hashlib
import json
import threading
from typing import Any, Callable

import numpy as np

from controller.params import Params
from controller.raceline.solve import RacelineError, optimize_raceline, relevant_params
from controller.raceline.files import raceline_from_dict, raceline_to_dict
from controller.track.check import raceable_track
from controller.track.geometry import Track, TrackError

from server.errors import Conflict, InvalidInput, NotFound, ServiceError

Progress = Callable[[float, str], None]


def checked_track(data: Any, name: str, robot_width_m: float | None = None) -> Track:
    """The Track of a track description if the robot (default: the vehicle parameters' width)
    can race it, else InvalidInput (422): what the API and the editor store."""
    try:
        return raceable_track(data, name=name, robot_width_m=robot_width_m)
    except TrackError as exc:
        raise InvalidInput(str(exc)) from None


def track_key(trk: Track) -> str:
    """Hash of a track's sampled geometry (centerline and widths, not its name)."""
    h = hashlib.sha256()
    for name in ("x", "y", "w_left", "w_right"):
        h.update(np.round(np.asarray(getattr(trk, name), dtype=float), 6).tobytes())
    return h.hexdigest()[:32]


def stored_raceline_fits(track_row: dict, raceline_row: dict) -> bool:
    """Whether a stored raceline row belongs to a stored track row (what the views draw):
    False too when the track itself can no longer be raced."""
    try:
        return raceline_fits(checked_track(track_row["data"], track_row["name"]), raceline_row["data"])
    except ServiceError:
        return False


def raceline_fits(trk: Track, data: Any) -> bool:
    """Whether raceline JSON `data` belongs to track `trk` (see the module docstring)."""
    if not isinstance(data, dict):
        return False
    key = data.get("track_key")
    if key is not None:
        return key == track_key(trk)
    try:
        x, y = np.asarray(data["x"], dtype=float), np.asarray(data["y"], dtype=float)
    except (KeyError, TypeError, ValueError):
        return False
    if x.ndim != 1 or x.shape != y.shape or len(x) < 4 or not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        return False
    s, e = trk.project(x, y)
    s, e = np.atleast_1d(s), np.atleast_1d(e)
    w_left, w_right = np.interp(s, trk.s, trk.w_left), np.interp(s, trk.s, trk.w_right)
    tol = 0.05 + 0.01 * max(float(np.max(trk.w_left)), float(np.max(trk.w_right)))
    inside = bool(np.all((e <= w_left + tol) & (e >= -(w_right + tol))))
    gaps = np.diff(np.sort(np.append(s, s.min() + trk.length_m)))  # round the lap
    return inside and float(gaps.max()) <= 0.05 * trk.length_m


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
            trk = raceable_track(row["data"], name=row["name"], robot_width_m=params.vehicle.robot_width_m)
        except TrackError as exc:
            raise InvalidInput(f"track {track_id}: {exc}") from None
        return trk

    def served(self, track_id: int) -> dict:
        """The stored raceline row of a track for readers: NotFound without one, Conflict
        when it does not fit the track (then it is stale: compute it again)."""
        trk = self.track(track_id)
        row = self.store.get_raceline(track_id)
        if row is None:
            raise NotFound(f"track {track_id} has no raceline yet: POST /api/tracks/{track_id}/raceline")
        if not raceline_fits(trk, row["data"]):
            raise Conflict(f"the stored raceline does not fit track {track_id}: "
                           f"compute it again (POST /api/tracks/{track_id}/raceline)")
        return row

    def stored(self, track_id: int, params: Params, trk: Track | None = None):
        """The stored raceline of the track if it fits the track and `params`, else None."""
        row = self.store.get_raceline(track_id)
        if row is None:
            return None
        if not raceline_fits(trk if trk is not None else self.track(track_id, params), row["data"]):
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
            rl = None if force else self.stored(track_id, params, trk)
            if rl is not None:
                if progress is not None:
                    progress(1.0, "stored raceline")
                return trk, rl, False
            rl = optimize_raceline(trk, params, progress=progress)
            self.store.save_raceline(track_id, {**raceline_to_dict(rl), "track_key": track_key(trk)},
                                     float(rl.lap_time_s))
            return trk, rl, True
