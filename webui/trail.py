"""The followed run's path in the live view, colored by |LTR| (green level, red at lift-off).

A trail point every TRAIL_STEP_M of travel. Points are drawn as line-segment nodes of
TRAIL_CHUNK segments: only the open (newest) chunk is re-sent as it grows; a full chunk is
closed and never sent again, and beyond TRAIL_MAX_CHUNKS the oldest go. Not thread-safe on
its own: the owner (webui.scene.LiveScene) calls it under its lock.
"""

from __future__ import annotations

import math

import numpy as np

from server.reports.draw import ltr_colors, polyline_segments, segment_colors

TRAIL_CHUNK = 200  # segments per trail node
TRAIL_MAX_CHUNKS = 60  # oldest chunks are removed beyond this (12 000 segments)
TRAIL_STEP_M = 0.02  # a trail point every 2 cm


class LtrTrail:
    def __init__(self, scene, name: str = "/trail"):
        self.scene, self.name = scene, name
        self.chunks: list = []  # closed chunk handles, oldest first
        self._open = None  # the growing chunk's handle
        self._pts: list[tuple[float, float, float]] = []  # (x, y, |LTR|) not yet in a closed chunk
        self._serial = 0  # node names are never reused
        self.dirty = False
        self.segments = 0

    def add(self, x: float, y: float, ltr: float) -> None:
        """A sample's position; kept when it is TRAIL_STEP_M from the last kept one."""
        if not self._pts or math.hypot(x - self._pts[-1][0], y - self._pts[-1][1]) >= TRAIL_STEP_M:
            self._pts.append((float(x), float(y), abs(float(ltr))))
            self.dirty = True

    def clear(self) -> None:
        for h in self.chunks + ([self._open] if self._open is not None else []):
            h.remove()
        self.chunks, self._open, self._pts = [], None, []
        self.segments = 0
        self.dirty = False

    def draw(self) -> None:
        """Send the new points: the open chunk is re-sent (<= TRAIL_CHUNK segments), full chunks close."""
        if not self.dirty:
            return
        self.dirty = False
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
