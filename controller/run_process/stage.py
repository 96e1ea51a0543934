"""Where a run is in its long work, as one small dict: what the dashboard and the run page show.

    {"name": "raceline", "fraction": 0.4, "detail": "IPOPT iteration 120"}   the server plans it
    {"name": "mpc_build"}                                  the run process builds plant and MPC
    {"name": "out_lap", "fraction": 0.3}                   the untimed lap before the timed ones
    {"name": "lap", "k": 2, "n": 10, "fraction": 0.55}     timed lap k of n, 55 % of its distance

`fraction` is of the stage's own work (of the lap's distance for laps), absent where nothing
measures it (building the MPC: a compile, or the cached one loaded). The raceline stage is
reported by the server (it plans the raceline before it starts the run process); the others by
the run process (`StageReporter`), from the distance the loop has driven.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

STAGES = ("raceline", "mpc_build", "out_lap", "lap")
MIN_STEP = 0.01  # a fraction reported again only once it moved this much...
MIN_INTERVAL_S = 0.25  # ...and at most this often on the wall clock (a new stage: at once)


def lap_stage(progress_m: float, length_m: float, out_laps: int, laps: int) -> dict[str, Any]:
    """The lap stage at `progress_m` of unwrapped arc length driven since the start line (the
    loop's `progress_m`: out-laps included): the out-lap, or timed lap k of n, with the share of
    its distance driven. Past the finish it stays at lap n, fraction 1."""
    driven = max(0.0, float(progress_m)) / float(length_m)
    index = int(math.floor(driven))  # 0-based lap being driven, out-laps first
    fraction = driven - index
    if index < out_laps:
        return {"name": "out_lap", "fraction": round(fraction, 3)}
    k = index - out_laps + 1
    if k > laps:
        return {"name": "lap", "k": laps, "n": laps, "fraction": 1.0}
    return {"name": "lap", "k": k, "n": laps, "fraction": round(fraction, 3)}


def stage_text(stage: dict[str, Any] | None) -> str:
    """The stage in words, as the pages say it (webui/static/js/stage.js): the 3D view's status."""
    if not stage:
        return ""
    f = stage.get("fraction")
    share = f" {round(100 * f)} %" if isinstance(f, (int, float)) else ""
    name = stage.get("name")
    if name == "raceline":
        return f"planning the raceline{share}"
    if name == "mpc_build":
        return "building the plant and the MPC"
    if name == "out_lap":
        return f"out-lap{share}"
    if name == "lap":
        return f"lap {stage.get('k')} of {stage.get('n')}{',' + share if share else ''}"
    return str(name)


class StageReporter:
    """Turns the loop's samples into stage messages: one for each new stage at once, then at
    most one per MIN_INTERVAL_S while its fraction moves by MIN_STEP (a lockstep lap takes about
    a second, so a run's messages stay few). `send(stage)` puts it on the pipe."""

    def __init__(self, send: Callable[[dict[str, Any]], None], length_m: float, out_laps: int, laps: int,
                 clock: Callable[[], float] = time.monotonic):
        self.send, self.length_m, self.out_laps, self.laps, self.clock = send, length_m, out_laps, laps, clock
        self.last: dict[str, Any] | None = None
        self.last_at = -math.inf
        self.best_m = 0.0  # the farthest driven: noise that dips backwards never moves a stage back

    def report(self, stage: dict[str, Any], force: bool = False) -> None:
        now, last = self.clock(), self.last
        same = last is not None and (last["name"], last.get("k")) == (stage["name"], stage.get("k"))
        if same and not force:
            moved = abs((stage.get("fraction") or 0.0) - (last.get("fraction") or 0.0))
            if moved < MIN_STEP or now - self.last_at < MIN_INTERVAL_S:
                return
        self.last, self.last_at = stage, now
        self.send(stage)

    def start(self) -> None:
        """The first lap (or the out-lap) at 0, as the run starts to drive."""
        self.report(lap_stage(0.0, self.length_m, self.out_laps, self.laps), force=True)

    def on_sample(self, progress_m: float) -> None:
        self.best_m = max(self.best_m, float(progress_m))
        self.report(lap_stage(self.best_m, self.length_m, self.out_laps, self.laps))
