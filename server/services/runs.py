"""Stored runs as the API reads and edits them: one run, a page of runs and how many match, notes
and tags, delete, a run's laps and samples, and the write generations the API's read cache keys
on (tests/test_layers.py: server.api holds no Store, so this is its way to the stored runs).

Starting, stopping and following a run are the run manager's; this is the record only."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from server.errors import NotFound
from server.services.reads import Reads

if TYPE_CHECKING:  # the store's module loads SQLAlchemy; the composition root builds the Store
    from server.db.store import Store

Row = dict[str, Any]


class RunService:
    """The runs of one Store. `reads`: the web UI's read service over the same store (its run
    read is the one both use)."""

    def __init__(self, store: Store, reads: Reads | None = None) -> None:
        self._store = store
        self._reads = reads if reads is not None else Reads(store)

    def find(self, run_id: int) -> Row | None:
        """The run's row, or None."""
        return self._reads.get_run(run_id)

    def get(self, run_id: int) -> Row:
        """The run's row, or NotFound (404)."""
        run = self.find(run_id)
        if run is None:
            raise NotFound(f"run {run_id} not found")
        return run

    def list(self, limit: int | None = None, offset: int = 0, *, track_id: int | None = None,
             plant: str | None = None, roll: bool | None = None, status: str | None = None,
             tags: Sequence[str] | None = None) -> list[Row]:
        """Runs matching every given filter (tags: having all of them), newest first; `limit`
        runs from `offset` (None: all)."""
        return self._store.list_runs(track_id=track_id, plant=plant, roll=roll, status=status,
                                     limit=limit, offset=offset, tags=tags)

    def count(self, *, track_id: int | None = None, plant: str | None = None, roll: bool | None = None,
              status: str | None = None, tags: Sequence[str] | None = None) -> int:
        """How many runs `list` gives with these filters and no limit."""
        return self._store.count_runs(track_id=track_id, plant=plant, roll=roll, status=status, tags=tags)

    def update(self, run_id: int, notes: str | None = None, tags: Sequence[str] | None = None) -> Row:
        """Set the run's notes and/or tags (None: unchanged); NotFound for an unknown run."""
        return self._store.update_run(run_id, notes=notes, tags=tags)

    def delete(self, run_id: int) -> bool:
        """Delete a run with its laps, samples and tags; False when absent; a live run: Conflict."""
        return self._store.delete_run(run_id)

    def laps(self, run_id: int, out_lap: bool = False) -> list[Row]:
        """The run's timed laps; with out_lap its out-lap (lap 0) first; NotFound for an unknown run."""
        return self._store.get_laps(run_id, out_lap=out_lap)

    def samples(self, run_id: int, lap: int | None = None) -> dict[str, list]:
        """Every sample column of the run (or of one lap) ordered by lap and t; NotFound for an
        unknown run."""
        return self._store.get_samples(run_id, lap=lap)

    def generation(self) -> int:
        """Bumped by every write this server's store makes: the key of a cached runs list."""
        return self._store.generation

    def run_generation(self, run_id: int) -> int:
        """Bumped by the writes of one run's laps and samples (and its deletion): the key of that
        run's cached laps, samples and what is computed from them."""
        return self._store.run_generation(run_id)
