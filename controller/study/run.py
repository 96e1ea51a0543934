"""Driving one study point, the way the server drives a run, with everything kept in memory.

`drive_point` builds the same `RunSpec` the run manager builds and drives it with
`controller.run_process.run.drive` (the run process's own body), so a study run gives the laps,
samples and summary a server run gives. The messages that would go over the pipe are kept
instead and returned as one `PointRun`, which the store writes in one transaction (all of the
run or none of it: a worker that dies mid-run leaves nothing to clean up).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from controller.params import Params, with_overrides
from controller.raceline.cache import cached_raceline
from controller.raceline.files import raceline_to_dict
from controller.run_process.run import Outbox, RunSpec, drive
from controller.track.geometry import track_from_dict


@dataclass
class PointRun:
    """A driven point: what the run process would have sent, in order."""

    laps: list[tuple[dict, dict[str, list]]] = field(default_factory=list)  # (lap row, samples)
    tail: tuple[int, dict[str, list]] | None = None  # samples after the last lap
    result: dict[str, Any] = field(default_factory=dict)  # the "result" or "error" message
    raceline_lap_time_s: float | None = None
    track_length_m: float | None = None
    wall_s: float = 0.0


class _Keep:
    """A pipe end that keeps what is sent: the laps, the tail and the result."""

    def __init__(self, out: PointRun):
        self.out = out

    def send(self, msg: dict) -> None:
        kind = msg.get("type")
        if kind == "lap":
            self.out.laps.append((msg["lap"], msg["samples"]))
        elif kind == "tail":
            self.out.tail = (msg["lap"], msg["samples"])
        elif kind in ("result", "error"):
            self.out.result = msg


def drive_point(track_data: dict, track_name: str, plant: str, roll: bool, laps: int, seed: int,
                params: dict[str, Any], raceline_dir: str | Path = "data/racelines", stop=None) -> PointRun:
    """Drive one point (lockstep); a run that fails is a PointRun with an "error" result. `stop`
    (a threading.Event): once set, the run ends at its next tick (its result says stopped)."""
    t0 = time.perf_counter()
    out = PointRun()
    try:
        p = with_overrides(Params(), params)
        trk = track_from_dict(track_data, name=track_name)
        rl = cached_raceline(trk, p, cache_dir=raceline_dir)
        out.raceline_lap_time_s, out.track_length_m = rl.lap_time_s, trk.length_m
        spec = RunSpec(run_id=0, track=track_data, track_name=track_name, raceline=raceline_to_dict(rl),
                       params=params, plant=plant, roll=roll, laps=laps, clock="lockstep", seed=seed,
                       sample_every=1_000_000, priority="normal")  # no live view: no samples messages
        outbox = Outbox(_Keep(out), max_live=1).start()
        try:
            msg = drive(spec, outbox, stop if stop is not None else threading.Event())
        finally:
            outbox.close()
        out.result = msg
    except Exception as exc:  # noqa: BLE001 - a run that cannot be built is a failed run, as on the server
        out.result = {"type": "error", "error": " ".join(f"{type(exc).__name__}: {exc}".split())}
    out.wall_s = time.perf_counter() - t0
    return out
