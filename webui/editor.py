"""Track editor (Viser): control points on the ground plane, live validity, save, raceline.

`TrackEditor(store, jobs, settings, host="127.0.0.1", port=...)` owns its own
`viser.ViserServer` (its scene is the editor's, not the live view's). In the browser:
click on the ground to add a control point (appended, or inserted into the nearest chord
when "insert" is ticked), drag a point to move it (snapped to z = 0), shift+click a point
to delete it, or select it and press "Delete selected point". The track is the periodic
spline of `controller.track.track_from_points` at the chosen width; after every change it
is checked with `validate_track` (the server's own check) and the message is shown, with
the problem spots drawn red: where the centerline or the boundaries cross, and the
boundary stretches that fold (radius below the half-width) or are too narrow for the robot.
Save writes it to the store (new, or the loaded track updated; a track that has runs is not
changed: its edit is saved as a new version, the store's rule); "Compute raceline" runs
`jobs.submit_raceline` with a progress bar and draws the result colored by speed. JSON in
the track file format imports from a text area or a file and exports to both.

Saving and computing a raceline are writes, so they need the operator token, as over the API
(`operator_token`, the server's; typed into the panel's "Operator token" field): without a
token on the server they are disabled. Editing, importing and exporting need none.

Every action is a method (`add_point`, `move_point`, `delete_point`, `set_width`, `save`,
`compute_raceline`, `import_json`, `export_json`, `load_track`), which the callbacks call.
"""

from __future__ import annotations

import json
import logging
import math
import re
import secrets
import threading
import time

import numpy as np

from controller.params import VehicleParams
from controller.track.geometry import TrackError
from server.errors import ServiceError
from server.services.racelines import checked_track, stored_raceline_fits
from server.reports.draw import (
    SPEED_STOPS,
    TRACK_RGB,
    decimate,
    esc,
    legend_html,
    polyline_segments,
    segment_colors,
    speed_colors,
    track_lines,
)
from webui.track_design import Analysis, analyze, ground_point, points_from_track_data

log = logging.getLogger("rollrace.webui")

POINT_RGB = (40, 110, 230)
FIRST_RGB = (30, 170, 70)
SELECTED_RGB = (250, 140, 20)
PROBLEM_RGB = (230, 30, 40)
POLYGON_RGB = (160, 170, 200)
POINT_RADIUS = 0.1
PICK_RADIUS = 0.2  # a click this close to a point selects it instead of adding one


class EditorError(Exception):
    """An editor action that cannot be done (the message says why)."""


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "track"


class TrackEditor:
    def __init__(self, store, jobs=None, settings=None, *, host: str = "127.0.0.1", port: int | None = None,
                 on_saved=None, robot_width_m: float | None = None, operator_token: str | None = None):
        self.store, self.jobs, self.settings = store, jobs, settings
        self.operator_token = operator_token if operator_token is not None else getattr(settings, "operator_token", None)
        self.host = host
        self.requested_port = int(port if port is not None else getattr(settings, "viser_port", 8081) + 1)
        self.on_saved = on_saved
        self.robot_width_m = float(robot_width_m if robot_width_m is not None else VehicleParams().robot_width_m)
        self.server = None
        self.port: int | None = None
        self._lock = threading.RLock()
        self.points: list[list[float]] = []
        self.width_m = 1.1
        self.name = "new track"
        self.track_id: int | None = None
        self.selected: int | None = None
        self.analysis = Analysis(False, "click on the ground to add control points (at least 4)")
        self._saved_data: dict | None = None
        self._point_nodes: list = []
        self.job_id: str | None = None
        self.job: dict | None = None
        self._raceline_for: dict | None = None
        self._labels: dict[str, int] = {}

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "TrackEditor":
        import viser

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, label="rollrace track editor",
                                        verbose=False)
        self.port = self.server.get_port()
        scene = self.server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/ground", width=30.0, height=30.0, plane="xy", cell_size=0.5, section_size=1.0,
                       cell_color=(210, 210, 215), section_color=(160, 160, 175), position=(0.0, 0.0, -0.002))
        scene.add_frame("/origin", axes_length=0.4, axes_radius=0.01)
        self.server.initial_camera.position = (0.0, -9.0, 11.0)
        self.server.initial_camera.look_at = (0.0, 0.0, 0.0)
        self._build_gui()
        self.server.on_client_connect(lambda _client: self.refresh_stored())

        @scene.on_click()
        def _(event) -> None:
            self._on_scene_click(event)

        @scene.on_click(modifier="shift")
        def _(event) -> None:
            self._on_scene_click(event, delete=True)

        self._redraw(points_changed=True)
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.stop()

    # --- panel ----------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", show_logo=False,
                            show_share_button=False)
        gui.add_markdown("**rollrace track editor** · [live view](../)  \n"
                         "<small>click the ground: add a point · drag a point: move it · "
                         "shift+click a point: delete it</small>")
        with gui.add_folder("Track"):
            self._stored = gui.add_dropdown("Stored tracks", ["(none)"], initial_value="(none)")
            self._load_btn = gui.add_button("Load selected track")
            self._new_btn = gui.add_button("New (empty)")
            self._name = gui.add_text("Name", self.name)
            self._width = gui.add_slider("Width [m]", min=0.3, max=3.0, step=0.05, initial_value=self.width_m)
            self._insert = gui.add_checkbox("Click inserts into the nearest chord", False)
            self._delete_btn = gui.add_button("Delete selected point", disabled=True)
            self._selected_md = gui.add_markdown("_no point selected_")
            self._valid_md = gui.add_markdown("")
        with gui.add_folder("Save"):
            self._token = gui.add_text("Operator token", "", hint="saving and raceline jobs need the operator token")
            self._save_btn = gui.add_button("Save to database", color="green")
            self._save_new_btn = gui.add_button("Save as a new track")
            self._save_md = gui.add_markdown("_not saved_")
        with gui.add_folder("Raceline"):
            self._rl_btn = gui.add_button("Compute raceline", disabled=self.jobs is None)
            self._progress = gui.add_progress_bar(0.0, animated=False)
            self._rl_md = gui.add_markdown("_save the track, then compute its raceline_")
            self._rl_legend = gui.add_html(legend_html("raceline speed", SPEED_STOPS, 0.0, 3.0, "m/s"), visible=False)
        with gui.add_folder("Import / export", expand_by_default=False):
            self._json = gui.add_text("Track JSON", "", multiline=True)
            self._import_btn = gui.add_button("Import from the text")
            self._upload = gui.add_upload_button("Import a file", mime_type="application/json")
            self._export_btn = gui.add_button("Export to the text")
            self._download_btn = gui.add_button("Download JSON")
            self._io_md = gui.add_markdown("")
        self.refresh_stored()

        def report(target_md, action):
            def cb(event) -> None:
                try:
                    msg = action(event)
                    if msg:
                        target_md.content = esc(msg)
                except (EditorError, TrackError, ServiceError, ValueError) as exc:
                    target_md.content = f"**{esc(str(exc))}**"
                except Exception as exc:  # noqa: BLE001 - store errors (conflict, unavailable) shown as text
                    log.exception("track editor action failed")
                    target_md.content = f"**error: {esc(str(exc))}**"
            return cb

        self._load_btn.on_click(report(self._io_md, lambda e: self.load_track(self._labels[self._stored.value])
                                       if self._stored.value in self._labels else "no stored track selected"))
        self._new_btn.on_click(report(self._io_md, lambda e: self.new()))
        self._delete_btn.on_click(report(self._selected_md, lambda e: self.delete_point(self.selected)
                                         if self.selected is not None else "no point selected"))
        self._save_btn.on_click(report(self._save_md, lambda e: self._saved_msg(self.save(token=self._token.value))))
        self._save_new_btn.on_click(report(self._save_md, lambda e: self._saved_msg(
            self.save(as_new=True, token=self._token.value))))
        self._rl_btn.on_click(report(self._rl_md, lambda e: f"job {self.compute_raceline(token=self._token.value)} queued"))
        self._import_btn.on_click(report(self._io_md, lambda e: self.import_json(self._json.value)))
        self._export_btn.on_click(report(self._io_md, lambda e: self._export_to_text()))
        self._download_btn.on_click(report(self._io_md, lambda e: self._download(e.client)))

        @self._upload.on_upload
        def _(event) -> None:
            f = self._upload.value
            try:
                self._io_md.content = esc(self.import_json(f.content.decode("utf-8"), default_name=f.name))
            except Exception as exc:  # noqa: BLE001
                self._io_md.content = f"**{esc(str(exc))}**"

        @self._width.on_update
        def _(_event) -> None:
            if abs(float(self._width.value) - self.width_m) > 1e-9:
                self.set_width(float(self._width.value))

        @self._name.on_update
        def _(_event) -> None:
            self.name = self._name.value.strip() or self.name

    def refresh_stored(self) -> None:
        rows = self.store.list_tracks()
        self._labels = {f"{r['name']} (#{r['id']})": r["id"] for r in rows}
        opts = list(self._labels) or ["(none)"]
        value = self._stored.value if self._stored.value in opts else opts[0]
        self._stored.options = opts
        self._stored.value = value

    def _saved_msg(self, row: dict) -> str:
        if row.get("parent_id") is not None and row.get("new_version"):
            return (f"saved as a new version, '{row['name']}' (#{row['id']}): track #{row['parent_id']} has runs, "
                    "which keep the geometry they ran on")
        return f"saved as '{row['name']}' (#{row['id']})"

    def check_token(self, given: str | None) -> bool:
        token = self.operator_token
        if not token or not given:
            return False
        return secrets.compare_digest(str(given).strip().encode(), token.encode())

    def _require_token(self, given: str | None, what: str) -> None:
        if not self.operator_token:
            raise EditorError(f"{what}: this server has no operator token, so writes are disabled")
        if not self.check_token(given):
            raise EditorError(f"{what}: the operator token is missing or wrong (type it under Save)")

    # --- editing (every callback ends here) -----------------------------------------------------

    def add_point(self, x: float, y: float, insert: bool | None = None) -> int:
        """Add a control point; its index. insert: into the nearest chord (None: the GUI's choice)."""
        with self._lock:
            insert = self._insert.value if insert is None and self.server is not None else bool(insert)
            k = len(self.points)
            if insert and len(self.points) >= 3:
                k = self._nearest_chord(x, y) + 1
            self.points.insert(k, [float(x), float(y)])
            self.selected = k
            self._redraw(points_changed=True)
            return k

    def _nearest_chord(self, x: float, y: float) -> int:
        p = np.asarray(self.points, float)
        a, b = p, np.roll(p, -1, axis=0)
        d = b - a
        t = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / np.maximum((d ** 2).sum(1), 1e-12), 0, 1)
        dist = np.hypot(a[:, 0] + t * d[:, 0] - x, a[:, 1] + t * d[:, 1] - y)
        return int(np.argmin(dist))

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
            node = self._point_nodes[k] if k < len(self._point_nodes) else None
            if node is not None:
                node.position = (float(x), float(y), 0.0)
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
                    self._point_nodes[i].color = self._point_color(i)
            self._update_selection_md()

    def set_width(self, width_m: float) -> None:
        with self._lock:
            if not (math.isfinite(width_m) and width_m > 0):
                raise EditorError("the width must be a positive number")
            self.width_m = float(width_m)
            if self.server is not None and abs(float(self._width.value) - self.width_m) > 1e-9:
                self._width.value = self.width_m
            self._redraw(points_changed=False)

    def new(self) -> str:
        with self._lock:
            self.points, self.selected, self.track_id, self._saved_data = [], None, None, None
            self.name = "new track"
            if self.server is not None:
                self._name.value = self.name
            self._clear_raceline("_save the track, then compute its raceline_")
            self._redraw(points_changed=True)
            return "new empty track"

    def data(self) -> dict:
        """The track as stored: {"width_m", "points"}."""
        return {"width_m": round(self.width_m, 4), "points": [[round(x, 4), round(y, 4)] for x, y in self.points]}

    @property
    def dirty(self) -> bool:
        return self._saved_data != self.data()

    # --- scene callbacks ------------------------------------------------------------------------

    def _on_scene_click(self, event, delete: bool = False) -> None:
        p = ground_point(event.ray_origin, event.ray_direction)
        if p is None:
            return
        k = self.nearest_point(*p)
        if delete:
            if k is not None:
                self.delete_point(k)
            return
        if k is not None:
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
        cur = np.asarray(self.points[k], float)
        q = cur + (end - start)[:2]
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

    def _point_color(self, k: int) -> tuple[int, int, int]:
        return SELECTED_RGB if k == self.selected else FIRST_RGB if k == 0 else POINT_RGB

    def _rebuild_points(self) -> None:
        scene = self.server.scene
        for node in self._point_nodes:
            node.remove()
        self._point_nodes = []
        for k, (x, y) in enumerate(self.points):
            node = scene.add_icosphere(f"/editor/points/p{k}", radius=POINT_RADIUS, color=self._point_color(k),
                                       subdivisions=2, position=(x, y, 0.0))

            def make(node):
                async def on_drag(event) -> None:
                    self._on_drag(node, event)
                return on_drag

            node.on_drag(make(node))
            self._point_nodes.append(node)

    def _redraw(self, points_changed: bool) -> None:
        """Re-check the track and redraw it (and the points when their number changed)."""
        with self._lock:
            self.analysis = analyze(self.points, self.width_m, self.robot_width_m, self.name) if self.points else \
                Analysis(False, "click on the ground to add control points (at least 4)")
            if self._raceline_for is not None and self._raceline_for != self.data():
                self._clear_raceline("_the track changed: save it and compute the raceline again_")
            if self.server is None:
                return
            scene = self.server.scene
            with self.server.atomic():
                if points_changed:
                    self._rebuild_points()
                self._draw_polygon(scene)
                self._draw_track(scene)
            a = self.analysis
            self._valid_md.content = ("**valid** · " + esc(a.message.removeprefix("valid: ")) if a.ok
                                      else "**not valid:** " + esc(a.message))
            self._update_selection_md()
            self._rl_btn.disabled = self.jobs is None or not a.ok

    def frame_camera(self) -> None:
        """Point every browser's camera (and new browsers') at the whole track."""
        if self.server is None or not self.points:
            return
        trk = self.analysis.track
        pts = np.vstack(trk.boundaries()) if trk is not None else np.asarray(self.points, float)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        c, ext = 0.5 * (lo + hi), max(float(np.max(hi - lo)), 2.0)
        look = (float(c[0] + 0.15 * ext), float(c[1]), 0.0)
        pos = (look[0] - 0.05 * ext, look[1] - 0.75 * ext, 0.9 * ext)
        self.server.initial_camera.position, self.server.initial_camera.look_at = pos, look
        for client in self.server.get_clients().values():
            try:
                with client.atomic():
                    client.camera.position, client.camera.look_at = pos, look
            except Exception:  # noqa: BLE001 - no camera state yet
                pass

    def _update_selection_md(self) -> None:
        if self.server is None:
            return
        k = self.selected
        if k is None or not 0 <= k < len(self.points):
            self._selected_md.content = f"_{len(self.points)} points, none selected_"
            self._delete_btn.disabled = True
        else:
            x, y = self.points[k]
            self._selected_md.content = f"point {k} of {len(self.points)}: ({x:.2f}, {y:.2f}) m"
            self._delete_btn.disabled = False

    def _draw_polygon(self, scene) -> None:
        if len(self.points) >= 2:
            p = np.asarray(self.points, float)
            scene.add_line_segments("/editor/polygon", polyline_segments(p[:, 0], p[:, 1], 0.002), POLYGON_RGB,
                                    thickness=0.01)
        else:
            scene.remove_by_name("/editor/polygon")

    def _draw_track(self, scene) -> None:
        a = self.analysis
        trk = a.track
        if trk is None:
            for n in ("center", "left", "right", "problems"):
                scene.remove_by_name(f"/editor/{n}")
            return
        step = int(round(0.05 / trk.ds))
        idx = decimate(len(trk.s), step)
        lines = track_lines(trk)
        scene.add_line_segments("/editor/center", lines["center"], (150, 150, 160), thickness=0.01)
        for side, bad in (("left", a.bad_left), ("right", a.bad_right)):
            # a decimated vertex is bad when any sample up to the next vertex is
            flags = np.logical_or.reduceat(bad, idx) if len(idx) else np.zeros(0, bool)
            rgb = np.where(flags[:, None], np.array(PROBLEM_RGB, np.uint8), np.array(TRACK_RGB, np.uint8))
            scene.add_line_segments(f"/editor/{side}", lines[side], segment_colors(rgb.astype(np.uint8)),
                                    thickness=0.04 if flags.any() else 0.03)
        if a.crossings:
            r = 0.25
            segs = []
            for x, y in a.crossings:
                segs += [[[x - r, y - r, 0.01], [x + r, y + r, 0.01]], [[x - r, y + r, 0.01], [x + r, y - r, 0.01]]]
            scene.add_line_segments("/editor/problems", np.asarray(segs, np.float32), PROBLEM_RGB, thickness=0.06)
        else:
            scene.remove_by_name("/editor/problems")

    def _clear_raceline(self, message: str) -> None:
        self._raceline_for = None
        if self.server is None:
            return
        self.server.scene.remove_by_name("/editor/raceline")
        self._rl_legend.visible = False
        self._rl_md.content = message
        self._progress.value = 0.0

    def _draw_raceline(self, row: dict) -> int:
        d = row["data"]
        x, y, v = (np.asarray(d[k], float) for k in ("x", "y", "v"))
        lo, hi = float(np.min(v)), float(np.max(v))
        self.server.scene.add_line_segments("/editor/raceline", polyline_segments(x, y, 0.006),
                                            segment_colors(speed_colors(v, lo, hi)), thickness=0.04)
        self._rl_legend.content = legend_html(f"raceline speed (lap {d.get('lap_time_s', float('nan')):.2f} s)",
                                              SPEED_STOPS, lo, hi, "m/s")
        self._rl_legend.visible = True
        self._raceline_for = self.data()
        return len(x)

    # --- store, jobs, files ---------------------------------------------------------------------

    def save(self, name: str | None = None, as_new: bool = False, token: str | None = None) -> dict:
        """Save the (valid) track: update the loaded one (a new version of it when it has
        runs: the returned row's id is then another), or create a new one. Needs the token."""
        self._require_token(token, "not saved")
        with self._lock:
            if not self.analysis.ok:
                raise EditorError(f"not saved: {self.analysis.message}")
            name = (name if name is not None else self.name).strip()
            if not name:
                raise EditorError("give the track a name")
            data = self.data()
            try:  # the gate POST /api/tracks applies, so the editor stores nothing the API would refuse
                checked_track(data, name, self.robot_width_m)
            except ServiceError as exc:
                raise EditorError(f"not saved: {exc}") from None
            existing = self.store.get_track(self.track_id) if self.track_id is not None and not as_new else None
            if existing is not None:
                kept = {k: v for k, v in existing["data"].items() if k == "description"}
                row = self.store.update_track(self.track_id, name, {**kept, **data})
                row = {**row, "new_version": row["id"] != self.track_id}
            else:
                row = self.store.create_track(name, data)
            self.track_id, self.name, self._saved_data = row["id"], row["name"], data
            if self.server is not None:
                self._name.value = self.name
                self._save_md.content = esc(self._saved_msg(row))
                self.refresh_stored()
        if self.on_saved is not None:
            try:
                self.on_saved(row)
            except Exception:  # noqa: BLE001
                log.exception("on_saved callback failed")
        return row

    def compute_raceline(self, wait: bool = False, timeout: float = 120.0, token: str | None = None) -> str:
        """Queue the raceline of the saved track; a thread follows the job's progress and draws
        the result. wait: block until it is drawn (for scripts and tests). Needs the token."""
        if self.jobs is None:
            raise EditorError("no job manager: the raceline cannot be computed here")
        self._require_token(token, "no raceline job")
        with self._lock:
            if not self.analysis.ok:
                raise EditorError(f"the track is not valid: {self.analysis.message}")
            if self.track_id is None or self.dirty:
                raise EditorError("save the track first")
            track_id, data = self.track_id, self.data()
            job_id = self.jobs.submit_raceline(track_id)
            self.job_id, self.job = job_id, self.jobs.get(job_id)
            if self.server is not None:
                self._progress.value = 0.0
                self._progress.animated = True
        t = threading.Thread(target=self._follow_job, args=(job_id, track_id, data), name="editor-raceline",
                             daemon=True)
        t.start()
        if wait:
            t.join(timeout)
        return job_id

    def _follow_job(self, job_id: str, track_id: int, data: dict) -> None:
        while True:
            job = self.jobs.get(job_id)
            with self._lock:
                self.job = job
                if self.server is not None:
                    self._progress.value = round(100.0 * float(job.get("progress") or 0.0), 1)
                    self._rl_md.content = esc(f"{job['status']}: {job.get('message') or ''}")
            if job["status"] in ("done", "failed"):
                break
            time.sleep(0.2)
        with self._lock:
            if self.server is not None:
                self._progress.animated = False
            if job["status"] == "failed":
                if self.server is not None:
                    self._rl_md.content = f"**raceline failed:** {esc(str(job.get('error')))}"
                return
            row = self.store.get_raceline(track_id)
            if row is None or self.track_id != track_id or self.data() != data:
                return  # the user moved on meanwhile
            if self.server is not None:
                n = self._draw_raceline(row)
                res = job.get("result") or {}
                self._rl_md.content = esc(f"raceline: lap {res.get('lap_time_s', float('nan')):.3f} s, "
                                                  f"{n} points, solved in {res.get('solve_time_s', float('nan')):.2f} s")
                self._progress.value = 100.0

    def load_track(self, track_id: int) -> str:
        row = self.store.get_track(track_id)
        if row is None:
            raise EditorError(f"track {track_id} not found")
        msg = self._set_from_data(row["data"], row["name"])
        with self._lock:
            self.track_id = row["id"]
            label = f"{row['name']} (#{row['id']})"
            if self.server is not None and label in self._labels:
                self._stored.value = label
            self._saved_data = self.data() if "points" in row["data"] and "width_m" in row["data"] else None
            rl = self.store.get_raceline(track_id)
            if rl is not None and not stored_raceline_fits(row, rl):
                rl = None  # a stored raceline of other geometry is not drawn as this track's
                if self.server is not None:
                    self._rl_md.content = "_the stored raceline does not fit this track: compute it again_"
            if rl is not None and self.server is not None and not self.dirty:
                self._draw_raceline(rl)
                self._rl_md.content = "stored raceline"
        return msg

    def import_json(self, text: str, default_name: str | None = None) -> str:
        """Replace the edited track with a track JSON ({"name"?, "width_m", "points" | "segments"})."""
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise EditorError(f"not JSON: {exc.msg} (line {exc.lineno})") from None
        if not isinstance(data, dict):
            raise EditorError("the track JSON must be an object")
        name = data.get("name") if isinstance(data.get("name"), str) else None
        if name is None and default_name:
            name = re.sub(r"\.json$", "", default_name)
        msg = self._set_from_data(data, name or "imported track")
        with self._lock:
            self.track_id, self._saved_data = None, None
        return msg + " (not saved yet)"

    def _set_from_data(self, data: dict, name: str) -> str:
        body = {k: v for k, v in data.items() if k != "name"}
        points, width, note = points_from_track_data(body, name)
        with self._lock:
            self.points, self.width_m, self.name, self.selected = points, width, name, None
            self._clear_raceline("_save the track, then compute its raceline_")
            if self.server is not None:
                self._name.value = name
                self._width.value = min(max(width, 0.3), 3.0)
            self._redraw(points_changed=True)
            self.frame_camera()
            a = self.analysis
        return f"'{name}': {len(points)} points" + (f", {note}" if note else "") + ("" if a.ok else f"; {a.message}")

    def export_json(self) -> str:
        return json.dumps({"name": self.name, **self.data()}, indent=2)

    def _export_to_text(self) -> str:
        self._json.value = self.export_json()
        return "exported to the text area"

    def _download(self, client) -> str:
        if client is None:
            raise EditorError("no browser to send the file to")
        client.send_file_download(f"{_slug(self.name)}.json", self.export_json().encode("utf-8"))
        return f"sent {_slug(self.name)}.json"
