"""The live view's state, without Viser: which run it follows and what that run's messages say.

`LiveModel(reads)` folds the run manager's hub messages ({"type": "status" | "sample" | "lap" |
"final" | "plan", "run_id", ...}, every run's) into the state of one followed run: its stored
row, the latest sample, the laps, the final message, the samples of the plots, the MPC's
predicted horizon, the trail, and the wheels' angle. The view (webui.scene.LiveScene) draws
from it; tests drive it with messages and read it back, no browser or Viser server needed.

Which run is followed: the one chosen (`set_follow(id)`), or, by default (`follow` None), the
newest running run: a run that speaks replaces the followed one when that one has finished,
when its id is higher, or when the followed one has been silent SILENT_S.

`changed` counts, per kind ("pose", "plot", "horizon", "text"), the changes of what a view
shows; a view keeps the counts it last drew and redraws a kind whose count moved. `lock` (one
RLock) guards the state; the view takes the same lock around its drawing.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from typing import Callable

import numpy as np

from controller.run_process.stage import stage_text
from server.reports.draw import esc
from server.services.reads import Reads
from webui.trail import TrailPoints

SILENT_S = 3.0  # a followed run silent this long gives way to any run that speaks
# the plots' and readout's columns of a sample, in this order (rows of `samples`)
SAMPLE_COLUMNS = ("t", "ltr", "a_y", "v", "solve_ms", "theta", "theta_star", "lean_target")
SAMPLES_KEPT = 4000  # 80 s at 50 Hz: more than any plot window


class LiveModel:
    def __init__(self, reads: Reads, *, wheel_radius_m: float | None = None,
                 on_switch: Callable[[dict | None], None] | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.reads = reads
        self.wheel_radius_m = wheel_radius_m  # None: the wheels' angle stays 0 (no robot drawn)
        self.on_switch = on_switch  # called under the lock with the newly followed run's row
        self.clock = clock
        self.lock = threading.RLock()
        self.follow: int | None = None  # None: the newest running run
        self.run_id: int | None = None
        self.run_row: dict | None = None
        self.run_final: dict | None = None
        self.laps: list[dict] = []
        self.lap = None
        self.latest: dict | None = None
        self.stage: dict | None = None  # the followed run's stage (status messages): raceline, MPC, lap k of n
        self.wheel_angle = 0.0
        self.samples: deque[tuple[float, ...]] = deque(maxlen=SAMPLES_KEPT)
        self.trail = TrailPoints()
        self.horizon: np.ndarray | None = None  # (N, 2) x, y of the latest plan of the followed run
        self.stats = {"messages": 0, "samples": 0}
        self.changed = {"pose": 0, "plot": 0, "horizon": 0, "text": 0}
        self._heard = 0.0  # clock time of the followed run's last message
        self._last_t: float | None = None

    # --- which run -------------------------------------------------------------------------------

    def set_follow(self, run_id: int | None) -> None:
        """Follow this run (None: the newest running run)."""
        with self.lock:
            self.follow = run_id
            if run_id is not None and run_id != self.run_id:
                self._switch(run_id)

    def follow_started(self, run_id: int) -> None:
        """A run just started from the view: followed at once, then as the newest running run."""
        with self.lock:
            self.follow = None
            self._switch(run_id)

    def _accept(self, rid: int) -> bool:
        if self.follow is not None:
            if rid != self.follow:
                return False
            if rid != self.run_id:
                self._switch(rid)
            return True
        if rid == self.run_id:
            self._heard = self.clock()
            return True
        silent = self.clock() - self._heard > SILENT_S
        if self.run_id is None or self.run_final is not None or rid > self.run_id or silent:
            self._switch(rid)
            return True
        return False

    def _switch(self, rid: int) -> None:
        self.run_id, self.run_final, self.laps, self.lap = rid, None, [], None
        self._heard = self.clock()
        self.latest, self._last_t, self.wheel_angle = None, None, 0.0
        self.samples.clear()
        self.trail.clear()
        self.horizon = None
        self.stage = None
        try:
            self.run_row = self.reads.get_run(rid)
        except Exception:  # noqa: BLE001 - the store unreachable: followed without its row
            self.run_row = None
        for kind in self.changed:
            self.changed[kind] += 1
        if self.on_switch is not None:
            self.on_switch(self.run_row)

    # --- messages --------------------------------------------------------------------------------

    def handle(self, msg: dict) -> None:
        """One live message; messages of a run not followed change nothing but the count."""
        kind, rid = msg.get("type"), msg.get("run_id")
        if rid is None:
            return
        with self.lock:
            self.stats["messages"] += 1
            if kind == "sample":
                if self._accept(rid):
                    self._on_sample(msg.get("sample") or {}, msg.get("lap"))
            elif kind == "status":
                if msg.get("status") == "running" and self._accept(rid) and msg.get("stage"):
                    self.stage = msg["stage"]
                    self.changed["text"] += 1
            elif kind == "plan":
                if rid == self.run_id and "x" in msg and "y" in msg:
                    appeared = self.horizon is None
                    self.horizon = np.column_stack([np.asarray(msg["x"], float), np.asarray(msg["y"], float)])
                    self.changed["horizon"] += 1
                    if appeared:
                        self.changed["text"] += 1
            elif rid == self.run_id:
                if kind == "lap":
                    self.laps.append(msg.get("lap") or {})
                    self.changed["text"] += 1
                elif kind == "final":
                    self.run_final = msg
                    self.changed["text"] += 1

    def _on_sample(self, s: dict, lap) -> None:
        t = s.get("t")
        v = s.get("v") or 0.0
        if (self.wheel_radius_m and t is not None and self._last_t is not None
                and 0.0 < t - self._last_t < 1.0):
            self.wheel_angle = (self.wheel_angle + v / self.wheel_radius_m * (t - self._last_t)) % (2 * math.pi)
        self._last_t = t
        had_loads, first = self.loads_reported, self.latest is None
        self.latest, self.lap = s, lap
        if first or self.loads_reported != had_loads:
            self.changed["text"] += 1
        self.changed["pose"] += 1
        self.changed["plot"] += 1
        self.stats["samples"] += 1
        if t is not None:
            self.samples.append(tuple(float(s.get(k) or 0.0) for k in SAMPLE_COLUMNS))
        x, y = s.get("x"), s.get("y")
        if x is not None and y is not None:
            self.trail.add(float(x), float(y), float(s.get("ltr") or 0.0))

    # --- what the view shows ---------------------------------------------------------------------

    @property
    def loads_reported(self) -> bool:
        """Whether the latest sample has the per-wheel loads (load_fr..load_rl)."""
        return self.latest is not None and self.latest.get("load_fr") is not None

    def plot_data(self, window_s: float, max_points: int = 300) -> np.ndarray:
        """Rows of SAMPLE_COLUMNS over the last `window_s` of simulated time, thinned to about
        `max_points`; two zero rows when there are fewer than two."""
        with self.lock:
            data = np.asarray(self.samples, dtype=float).reshape(-1, len(SAMPLE_COLUMNS))
        if len(data):
            data = data[data[:, 0] >= data[-1, 0] - window_s]
            data = data[:: max(1, len(data) // max_points)]
        return data if len(data) >= 2 else np.zeros((2, len(SAMPLE_COLUMNS)))

    def status_md(self) -> str:
        """The followed run in markdown: its settings, the last lap, live or how it ended."""
        with self.lock:
            if self.run_id is None:
                return "_no run yet_"
            r = self.run_row or {}
            head = f"**run #{self.run_id}**"
            if r:
                head += f" · {r.get('plant')} · roll {'ON' if r.get('roll') else 'OFF'} · {r.get('laps_requested')} laps"
                if r.get("v_max"):
                    head += f" · v_max {r['v_max']:.2f} m/s"
            lines = [head]
            if self.laps:
                last = self.laps[-1]
                lt = last.get("time_s")
                lines.append(f"lap {last.get('lap', len(self.laps))}: {lt:.3f} s" if isinstance(lt, (int, float))
                             else f"{len(self.laps)} laps done")
            if self.run_final is not None:
                err = self.run_final.get("error")
                lines.append(f"**{self.run_final.get('status')}**" + (f": {esc(str(err))}" if err else "")
                             + f" · [replay it](?run={self.run_id})")  # this page again, with the replay open
            else:
                lines.append(f"live · {stage_text(self.stage)}" if self.stage else "live")
            return "  \n".join(lines)

    def notes_md(self) -> str:
        """What the overlays show for this run: load arrows or not, the horizon or not."""
        with self.lock:
            loads = "per-wheel load arrows (length: load / (m g / 4), red near lift-off)"
            if self.latest is not None and not self.loads_reported:
                loads = "wheel loads: not reported by this plant (bicycle)"
            horizon = "MPC horizon: magenta" if self.horizon is not None else "MPC horizon: not in the telemetry"
            return f"<small>{loads}<br>{horizon}</small>"
