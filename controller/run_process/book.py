"""A run's telemetry, buffered until its lap completes, then handed out with the lap's row.

Memory holds at most the lap in progress: `on_lap` returns the completed lap's row (the
paper's metrics, `controller.laps.lap_table`) and its samples, and drops them here.
`take_remaining` hands out what is left when the run ends (the lap in progress, or a
completed run's finish-line sample), to be saved under the next lap number without a row.
"""

from __future__ import annotations

import dataclasses

from controller.jsonsafe import clean
from controller.laps import Lap, lap_table


class LapBuffer:
    def __init__(self, out_laps: int = 0):
        self.out_laps = out_laps  # untimed laps first: their lap (and their samples' lap) is 0
        self.out_done = 0
        self.rows: dict[str, list] = {}
        self.base = 0  # global sample index of rows[...][0]: handed-out laps' samples are dropped
        self.count = 0  # samples seen so far
        self.laps_done = 0
        self.sim_time_s = 0.0

    def on_sample(self, row: dict) -> None:
        rows = self.rows
        for k, v in row.items():
            col = rows.get(k)
            if col is None:
                col = rows[k] = [None] * (self.count - self.base)  # a column that appears late
            col.append(v)
        self.count += 1
        self.sim_time_s = row["t"]

    def on_lap(self, lap: Lap) -> tuple[dict, dict[str, list]]:
        """(the lap's row, its samples as columns); both are dropped from the buffer."""
        i0, i1 = lap.i_start - self.base, lap.i_end - self.base
        cols = {k: v[i0:i1] for k, v in self.rows.items()}
        local = dataclasses.replace(lap, i_start=0, i_end=i1 - i0)
        row = clean(lap_table(cols, [local])[0])
        for v in self.rows.values():
            del v[:i1]
        self.base = lap.i_end
        if lap.lap == 0:
            self.out_done += 1
        self.laps_done = lap.lap
        return row, cols

    @property
    def current_lap(self) -> int:
        """The lap now being driven: 0 during an out-lap, else the next timed lap's number."""
        return 0 if self.out_done < self.out_laps else self.laps_done + 1

    def pending(self) -> int:
        """Samples not yet handed out."""
        return len(next(iter(self.rows.values()))) if self.rows else 0

    def take_remaining(self) -> dict[str, list]:
        """The samples after the last lap (columns), emptied here; {} when there are none."""
        if self.pending() == 0:
            return {}
        out = {k: list(v) for k, v in self.rows.items()}
        for v in self.rows.values():
            v.clear()
        self.base = self.count
        return out
