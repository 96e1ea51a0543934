"""The followed run's path in the live view, colored by |LTR| (green level, red at lift-off).

`TrailPoints` is the data (no Viser): a trail point every TRAIL_STEP_M of travel, kept by the
live model (webui.live_model). `LtrTrail` draws them into a scene as line-segment nodes of
TRAIL_CHUNK segments: only the open (newest) chunk is re-sent as it grows; a full chunk is
closed and never sent again, and beyond TRAIL_MAX_CHUNKS the oldest go. Neither is thread-safe
on its own: their owner (webui.scene.LiveScene) calls them under the model's lock.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from server.reports.draw import ltr_colors, polyline_segments, segment_colors

TRAIL_CHUNK = 200  # segments per trail node
TRAIL_MAX_CHUNKS = 60  # oldest chunks are removed beyond this (12 000 segments)
TRAIL_STEP_M = 0.02  # a trail point every 2 cm


class TrailPoints:
    """The kept (x, y, |LTR|) points of one run's trail. `kept` counts every point kept since
    the last clear and `generation` counts the clears, so a drawer knows what is new."""

    def __init__(self, keep: int = (TRAIL_MAX_CHUNKS + 1) * TRAIL_CHUNK):
        self.points: deque[tuple[float, float, float]] = deque(maxlen=keep)
        self.kept = 0
        self.generation = 0

    def add(self, x: float, y: float, ltr: float) -> bool:
        """A sample's position; kept (True) when it is TRAIL_STEP_M from the last kept one."""
        if self.points and math.hypot(x - self.points[-1][0], y - self.points[-1][1]) < TRAIL_STEP_M:
            return False
        self.points.append((float(x), float(y), abs(float(ltr))))
        self.kept += 1
        return True

    def clear(self) -> None:
        self.points.clear()
        self.kept = 0
        self.generation += 1

    def since(self, kept: int) -> list[tuple[float, float, float]]:
        """The points kept after the first `kept` (as many as are still held)."""
        n = min(self.kept - kept, len(self.points))
        return list(self.points)[len(self.points) - n:] if n > 0 else []


class LtrTrail:
    def __init__(self, scene, name: str = "/trail"):
        self.scene, self.name = scene, name
        self.chunks: list = []  # closed chunk handles, oldest first
        self._open = None  # the growing chunk's handle
        self._pts: list[tuple[float, float, float]] = []  # (x, y, |LTR|) not yet in a closed chunk
        self._serial = 0  # node names are never reused
        self._seen = (0, 0)  # (generation, kept) of the TrailPoints last drawn
        self.segments = 0

    def dirty(self, points: TrailPoints) -> bool:
        return (points.generation, points.kept) != self._seen

    def clear(self) -> None:
        for h in self.chunks + ([self._open] if self._open is not None else []):
            h.remove()
        self.chunks, self._open, self._pts = [], None, []
        self.segments = 0

    def draw(self, points: TrailPoints) -> None:
        """Send the points new since the last draw: the open chunk is re-sent (<= TRAIL_CHUNK
        segments), full chunks close; a cleared TrailPoints clears the drawing first."""
        if not self.dirty(points):
            return
        generation, kept = self._seen
        if points.generation != generation or points.kept - kept > len(points.points):
            self.clear()  # another run, or more new points than are held: drawn afresh, no gap
            kept = points.kept - len(points.points)
        self._pts.extend(points.since(kept))
        self._seen = (points.generation, points.kept)
        while len(self._pts) >= 2:
            a = np.asarray(self._pts[:TRAIL_CHUNK + 1])
            seg = polyline_segments(a[:, 0], a[:, 1], 0.008, closed=False)
            col = segment_colors(ltr_colors(a[:, 2]), closed=False)
            if self._open is None:
                self._serial += 1
                self._open = self.scene.add_line_segments(f"{self.name}/c{self._serial}", seg, col, thickness=0.03)
            else:
                self._open.points = seg
                self._open.colors = col
            if len(seg) < TRAIL_CHUNK:
                break
            self.chunks.append(self._open)
            self._open = None
            self._pts = self._pts[TRAIL_CHUNK:]  # the next chunk starts where this one ends
            while len(self.chunks) > TRAIL_MAX_CHUNKS:
                self.chunks.pop(0).remove()
        self.segments = TRAIL_CHUNK * len(self.chunks) + max(0, len(self._pts) - 1)
