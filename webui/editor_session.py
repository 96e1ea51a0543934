"""One browser's track editing: its unsaved control points, validity, saving and raceline job.

`webui.editor.TrackEditor` makes an `EditSession` per Viser client (a browser tab), drawn in
that client's own scene (`client.scene`) with its own panel (`webui.editor_panel`), so two
people editing at once never see each other's unsaved points. A session without a client
(scripts) edits without drawing.

Scene clicks and drags are queued in arrival order and applied by one worker thread per
session: none is dropped while the previous one is still being checked, and they are applied
in the order the browser sent them (viser runs plain callbacks on a thread pool, in any order).
A click inserts the point into the nearest segment of the closed loop (`insertion_index`),
or appends it in "append" mode. Saving, the raceline job and track files are in
`webui.editor_store.StoreActions`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque

import numpy as np

from webui.editor_draw import draw_polygon, draw_raceline, draw_track, point_color, POINT_RADIUS
from webui.editor_panel import EditorPanel
from webui.editor_store import StoreActions
from webui.track_design import Analysis, EditorError, analyze, ground_point, insertion_index

__all__ = ["EditorError", "EditSession"]

log = logging.getLogger("rollrace.webui")

PICK_RADIUS = 0.2  # a click this close to a point selects it instead of adding one
EMPTY = "click on the ground to add control points (at least 4)"


class EditSession(StoreActions):
    def __init__(self, editor, client=None):
        self.editor, self.client = editor, client
        self.scene = client.scene if client is not None else None
        self._lock = threading.RLock()
        self.points: list[list[float]] = []
        self.width_m = 1.1
        self.name = "new track"
        self.track_id: int | None = None
        self.selected: int | None = None
        self.append = False
        self.analysis = Analysis(False, EMPTY)
        self._saved_data: dict | None = None
        self._point_nodes: list = []
        self.job_id: str | None = None
        self.job: dict | None = None
        self.progress_seen: list[float] = []  # the progress bar's values during the last job
        self._raceline_for: dict | None = None
        self._events: deque = deque()
        self._wake = threading.Condition()
        self._busy = False
        self._closed = False
        self.panel = None
        if client is not None:
            self.panel = EditorPanel(self, client)
            self._worker = threading.Thread(target=self._drain, name=f"editor-{client.client_id}", daemon=True)
            self._worker.start()
            self._redraw(points_changed=True)

    def close(self) -> None:
        with self._wake:
            self._closed = True
            self._wake.notify_all()

    # --- the event queue (clicks, drags) ---------------------------------------------------------

    def enqueue(self, kind: str, event, node=None) -> None:
        """Queue a scene event ("click", "delete", "drag"); a drag update replaces a queued
        update of the same point (only where it ends matters), nothing else is merged."""
        with self._wake:
            if (kind == "drag" and getattr(event, "phase", None) == "update" and self._events
                    and self._events[-1][0] == "drag" and self._events[-1][2] is node
                    and self._events[-1][1].phase == "update"):
                self._events[-1] = (kind, event, node)
            else:
                self._events.append((kind, event, node))
            self._wake.notify_all()

    def wait_idle(self, timeout: float = 30.0) -> bool:
        """Block until every queued event is applied (scripts, tests)."""
        end = time.monotonic() + timeout
        with self._wake:
            while self._events or self._busy:
                if not self._wake.wait(max(0.0, end - time.monotonic())) and time.monotonic() >= end:
                    return False
        return True

    def _drain(self) -> None:
        while True:
            with self._wake:
                while not self._events and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                kind, event, node = self._events.popleft()
                self._busy = True
            try:
                if kind == "drag":
                    self._on_drag(node, event)
                else:
                    self._on_scene_click(event, delete=kind == "delete")
            except Exception:  # noqa: BLE001 - one bad event must not stop the queue
                log.exception("track editor event failed")
            finally:
                with self._wake:
                    self._busy = False
                    self._wake.notify_all()

    # --- editing (every callback ends here) -----------------------------------------------------

    def add_point(self, x: float, y: float, append: bool | None = None) -> int:
        """Add a control point; its index. append: at the end (None: the panel's mode); else
        into the nearest segment of the closed loop."""
        with self._lock:
            append = self.append if append is None else bool(append)
            k = len(self.points) if append else insertion_index(self.points, x, y)
            self.points.insert(k, [float(x), float(y)])
            self.selected = k
            self._redraw(points_changed=True)
            return k

    def nearest_point(self, x: float, y: float, radius: float = PICK_RADIUS) -> int | None:
        if not self.points:
            return None
        p = np.asarray(self.points, float)
        dist = np.hypot(p[:, 0] - x, p[:, 1] - y)
        k = int(np.argmin(dist))
        return k if dist[k] <= radius else None

    def move_point(self, k: int, x: float, y: float) -> None:
        with self._lock:
            if not 0 <= k < len(self.points):
                raise EditorError(f"no point {k}")
            self.points[k] = [float(x), float(y)]
            if k < len(self._point_nodes):
                self._point_nodes[k].position = (float(x), float(y), 0.0)
            self._redraw(points_changed=False)

    def delete_point(self, k: int | None) -> str:
        with self._lock:
            if k is None or not 0 <= k < len(self.points):
                raise EditorError("no point selected")
            self.points.pop(k)
            self.selected = None
            self._redraw(points_changed=True)
            return f"deleted point {k}"

    def select(self, k: int | None) -> None:
        with self._lock:
            old, self.selected = self.selected, k
            for i in (old, k):
                if i is not None and i < len(self._point_nodes):
                    self._point_nodes[i].color = point_color(i, self.selected)
            if self.panel is not None:
                self.panel.show_selection()

    def set_width(self, width_m: float) -> None:
        with self._lock:
            if not (math.isfinite(width_m) and width_m > 0):
                raise EditorError("the width must be a positive number")
            self.width_m = float(width_m)
            if self.panel is not None:
                self.panel.show_width(self.width_m)
            self._redraw(points_changed=False)

    def new(self) -> str:
        with self._lock:
            self.points, self.selected, self.track_id, self._saved_data = [], None, None, None
            self.name = "new track"
            if self.panel is not None:
                self.panel.show_name(self.name)
            self._clear_raceline("_save the track, then compute its raceline_")
            self._redraw(points_changed=True)
            return "new empty track"

    def data(self) -> dict:
        """The track as stored: {"width_m", "points"}."""
        return {"width_m": round(self.width_m, 4), "points": [[round(x, 4), round(y, 4)] for x, y in self.points]}

    @property
    def dirty(self) -> bool:
        return self._saved_data != self.data()

    # --- scene callbacks (from the queue) -------------------------------------------------------

    def _on_scene_click(self, event, delete: bool = False) -> None:
        p = ground_point(event.ray_origin, event.ray_direction)
        if p is None:
            return
        with self._lock:
            k = self.nearest_point(*p)
            if delete:
                if k is not None:
                    self.delete_point(k)
            elif k is not None:
                self.select(k)
            else:
                self.add_point(*p)

    def _drag_target(self, k: int, event) -> tuple[float, float] | None:
        """Ground position under the pointer: the camera ray through `end_position` meets z = 0;
        without a camera, the grab point's displacement with z dropped."""
        end = np.asarray(event.end_position, float)
        client = getattr(event, "client", None)
        if client is not None:
            try:
                cam = np.asarray(client.camera.position, float)
                p = ground_point(cam, end - cam)
                if p is not None:
                    return p
            except Exception:  # noqa: BLE001 - no camera state yet
                pass
        start = np.asarray(event.start_position, float)
        q = np.asarray(self.points[k], float) + (end - start)[:2]
        return float(q[0]), float(q[1])

    def _on_drag(self, node, event) -> None:
        with self._lock:
            # by identity: handles compare equal by their properties
            k = next((i for i, n in enumerate(self._point_nodes) if n is node), None)
            if k is None:
                return
            if event.phase == "start":
                self.select(k)
                return
            p = self._drag_target(k, event)
            if p is not None:
                self.move_point(k, *p)

    # --- drawing --------------------------------------------------------------------------------

    def _rebuild_points(self) -> None:
        for node in self._point_nodes:
            node.remove()
        self._point_nodes = []
        for k, (x, y) in enumerate(self.points):
            node = self.scene.add_icosphere(f"/editor/points/p{k}", radius=POINT_RADIUS,
                                            color=point_color(k, self.selected), subdivisions=2, position=(x, y, 0.0))

            def make(node):
                async def on_drag(event) -> None:
                    self.enqueue("drag", event, node)
                return on_drag

            node.on_drag(make(node))
            self._point_nodes.append(node)

    def _redraw(self, points_changed: bool) -> None:
        """Re-check the track and redraw it (and the points when their number changed)."""
        with self._lock:
            self.analysis = (analyze(self.points, self.width_m, self.editor.robot_width_m, self.name)
                             if self.points else Analysis(False, EMPTY))
            if self._raceline_for is not None and self._raceline_for != self.data():
                self._clear_raceline("_the track changed: save it and compute the raceline again_")
            if self.scene is None:
                return
            with self.client.atomic():
                if points_changed:
                    self._rebuild_points()
                draw_polygon(self.scene, self.points)
                draw_track(self.scene, self.analysis)
            self.panel.show_analysis()

    def frame_camera(self) -> None:
        """Point this browser's camera at the whole track, left of the panel."""
        if self.client is None or not self.points:
            return
        trk = self.analysis.track
        pts = np.vstack(trk.boundaries()) if trk is not None else np.asarray(self.points, float)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c, ext = 0.5 * (lo + hi), max(float(np.max(hi - lo)), 2.0)
        look = (float(c[0] + 0.2 * ext), float(c[1]), 0.0)
        pos = (look[0] - 0.05 * ext, look[1] - 0.8 * ext, 0.95 * ext)
        try:
            with self.client.atomic():
                self.client.camera.position, self.client.camera.look_at = pos, look
        except Exception:  # noqa: BLE001 - no camera state yet
            pass

    def _clear_raceline(self, message: str) -> None:
        self._raceline_for = None
        if self.scene is None:
            return
        self.scene.remove_by_name("/editor/raceline")
        self.panel.show_legend(None)
        self.panel.show_rl_message(message, markdown=True)
        self.panel.show_progress(0.0, False)

    def _draw_raceline(self, row: dict) -> int:
        n, legend = draw_raceline(self.scene, row["data"])
        self.panel.show_legend(legend)
        self._raceline_for = self.data()
        return n
