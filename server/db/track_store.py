"""The store's tracks and racelines (a part of `server.db.store.Store`, which mixes it in):
a track with runs is immutable, new data for it makes a new version; deleting a track
deletes its raceline; a track with runs is not deleted. The rules are in store.py's docstring.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import Any

from sqlalchemy import delete, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from server.db.models import Raceline, Run, Track, utcnow
from server.db.rows import finite, raceline_dict, require_dict, require_name, track_dict
from server.db.unit_of_work import StoreBase
from server.errors import Conflict, NotFound, ServiceError


class TrackStore(StoreBase):
    # ------------------------------------------------------------------ tracks
    def create_track(self, name: str, data: Mapping[str, Any]) -> dict[str, Any]:
        name, data = require_name(name), require_dict(data, "track data")
        with self._unique_name(name) as s:
            if s.scalar(select(Track.id).where(Track.name == name)) is not None:
                raise Conflict(f"a track named '{name}' already exists")
            now = utcnow()
            track = Track(name=name, data=data, created_at=now, updated_at=now)
            s.add(track)
            s.flush()
            return track_dict(track)

    @contextmanager
    def _unique_name(self, name: str) -> Iterator[Session]:
        """A transaction that writes a track name: a concurrent writer's duplicate (the unique
        index firing at commit) reads as the same conflict as the one checked up front."""
        try:
            with self.transaction() as s:
                yield s
        except ServiceError as exc:
            if isinstance(exc.__cause__, IntegrityError):
                raise Conflict(f"a track named '{name}' already exists") from exc
            raise

    def list_tracks(self) -> list[dict[str, Any]]:
        with self.transaction() as s:
            return [track_dict(t) for t in s.scalars(select(Track).order_by(Track.name, Track.id))]

    def get_track(self, track_id: int) -> dict[str, Any] | None:
        with self.transaction() as s:
            track = s.get(Track, track_id)
            return None if track is None else track_dict(track)

    def get_track_by_name(self, name: str) -> dict[str, Any] | None:
        with self.transaction() as s:
            track = s.scalar(select(Track).where(Track.name == name.strip()))
            return None if track is None else track_dict(track)

    def update_track(self, track_id: int, name: str, data: Mapping[str, Any]) -> dict[str, Any] | None:
        """Rename and/or replace the data; None when there is no such track.

        A track with runs is immutable (its runs keep the geometry they ran on): new data for
        it makes a new track, one version up, whose parent is this one, named `name`, or
        "<name> (vN)" when `name` is this track's own; this track stays as it was, with its
        runs and its raceline. The returned row is the new track then (another id). Renaming a
        track with runs, its data unchanged, renames it in place.
        """
        name, data = require_name(name), require_dict(data, "track data")
        with self._unique_name(name) as s:
            # FOR UPDATE: a run being created on this track (its FK's KEY SHARE lock) waits.
            track = s.scalar(select(Track).where(Track.id == track_id).with_for_update())
            if track is None:
                return None
            clash = s.scalar(select(Track.id).where(Track.name == name, Track.id != track_id))
            if clash is not None:
                raise Conflict(f"a track named '{name}' already exists")
            has_runs = s.scalar(select(func.count(Run.id)).where(Run.track_id == track_id)) > 0
            if data != track.data and has_runs:
                return self._new_version(s, track, name, data)
            if data != track.data:
                s.execute(delete(Raceline).where(Raceline.track_id == track_id))  # no longer fits
            track.name, track.data = name, data
            track.updated_at = utcnow()
            s.flush()
            return track_dict(track)

    @staticmethod
    def _new_version(s: Session, parent: Track, name: str, data: dict[str, Any]) -> dict[str, Any]:
        version = parent.version + 1
        if name == parent.name:
            base = re.sub(r" \(v\d+\)$", "", name)
            while True:
                name = f"{base[: 200 - len(f' (v{version})')]} (v{version})"
                if s.scalar(select(Track.id).where(Track.name == name)) is None:
                    break
                version += 1
        now = utcnow()
        track = Track(name=name, data=data, version=version, parent_id=parent.id, created_at=now, updated_at=now)
        s.add(track)
        s.flush()
        return track_dict(track)

    def delete_track(self, track_id: int) -> bool:
        """Delete a track and its raceline; False when absent; Conflict when it has runs."""
        conflict = Conflict(f"track {track_id} has runs; delete them first")
        try:
            with self.transaction() as s:
                n_runs = s.scalar(select(func.count(Run.id)).where(Run.track_id == track_id))
                if n_runs:
                    raise Conflict(f"track {track_id} has {n_runs} run(s); delete them first")
                return s.execute(delete(Track).where(Track.id == track_id)).rowcount > 0
        except ServiceError as exc:
            if isinstance(exc.__cause__, IntegrityError):  # a run was added meanwhile (RESTRICT)
                raise conflict from exc
            raise

    # --------------------------------------------------------------- racelines
    def save_raceline(self, track_id: int, data: Mapping[str, Any], lap_time_s: float | None) -> dict[str, Any]:
        """Store the track's raceline, replacing the one it had."""
        data = require_dict(data, "raceline data")
        lap_time = finite(lap_time_s, "lap_time_s", optional=True)
        for attempt in (1, 2):  # a concurrent save of the same track can win the unique key once
            try:
                with self.transaction() as s:
                    if s.get(Track, track_id) is None:
                        raise NotFound(f"no track {track_id}")
                    s.execute(delete(Raceline).where(Raceline.track_id == track_id))
                    raceline = Raceline(track_id=track_id, data=data, lap_time_s=lap_time)
                    s.add(raceline)
                    s.flush()
                    return raceline_dict(raceline)
            except ServiceError as exc:
                if attempt == 2 or not isinstance(exc.__cause__, IntegrityError):
                    raise
        raise AssertionError("unreachable")

    def get_raceline(self, track_id: int) -> dict[str, Any] | None:
        with self.transaction() as s:
            raceline = s.scalar(select(Raceline).where(Raceline.track_id == track_id))
            return None if raceline is None else raceline_dict(raceline)
