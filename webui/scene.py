"""Live view (Viser): the robot, the track, the raceline by speed and the LTR overlays of a run.

`LiveScene(store, manager, jobs, settings, operator_token=token)` owns one
`viser.ViserServer` bound to 127.0.0.1 (port `settings.viser_port`, or the next free one:
read `scene.port`) and, unless `editor=False`, the track editor's own server
(`webui.editor.TrackEditor`, `scene.editor_port`). `start()` builds the scene and the panel
and starts one thread that reads `manager.subscribe(None)` (every run's messages) and
updates the scene: the robot pose at `render_hz` (30 Hz), the plots and readouts at
`plot_hz` (10 Hz). Viser handles are thread-safe (every property write goes through the
server's locked message buffer), so the thread writes them directly.

What is drawn:
- the selected track (dropdown of stored tracks): centerline, both boundaries, the start
  line; its stored raceline colored by speed, with a legend;
- the followed run (the newest running one, or one chosen in a dropdown): the Go2-W posed
  from each sample (`server.reports.robot_view.RobotView`: base x, y, psi, roll theta, legs leaned,
  wheels spun by v / r), a trail colored by |LTR| (line-segment chunks of 200 segments,
  appended in batches), per-wheel load arrows when the plant reports `load_fr..load_rl`,
  the MPC's predicted horizon from the run's `{"type": "plan", "x": [...], "y": [...]}`
  messages (10 Hz), roll theta vs theta* side by side
  (readout and a uPlot), uPlots of LTR, a_y, v and solve time.
- per browser: run control (`webui.run_control`: plant, roll ON/OFF, laps, v_max, Start, Stop,
  E-stop), unlocked only by the operator token typed into that browser's (masked) token field;
  the replay of a finished run (`webui.replay`: timeline, play/pause, speed), opened from its
  folder or by the page URL `/viser/?run=ID&t=12.3` (the query reaches Viser through
  `webui.proxy`; `client_query` reads it).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

from controller.params import Params, VehicleParams
from controller.track.geometry import TrackError, track_from_dict
from server.errors import FailureLog
from server.services.racelines import stored_raceline_fits
from server.reports.draw import (
    CENTER_RGB,
    HORIZON_RGB,
    LTR_STOPS,
    SPEED_STOPS,
    START_RGB,
    TRACK_RGB,
    esc,
    legend_html,
    ltr_colors,
    polyline_segments,
    segment_colors,
    speed_colors,
    track_lines,
    track_view,
)
from webui.editor_draw import raceline_legend
from webui.replay import RUNS_LISTED, ReplayPanel
from webui.run_control import RunControl
from webui.secret_field import token_source
from webui.trail import LtrTrail

log = logging.getLogger("rollrace.webui")


# --- the live scene -----------------------------------------------------------------------

AUTO = "newest running run"
PLOT_SERIES = {  # key -> (title, column, y range or None)
    "ltr": ("LTR", "ltr", (-1.0, 1.0)),
    "a_y": ("a_y [m/s^2]", "a_y", None),
    "v": ("v [m/s]", "v", None),
    "solve_ms": ("MPC solve time [ms]", "solve_ms", None),
}
WHEELS = ("fr", "fl", "rr", "rl")
SILENT_S = 3.0  # a followed run silent this long gives way to any run that speaks


def client_query(server, client) -> dict[str, str]:
    """The query of the URL a client's WebSocket reached Viser with (webui.proxy passes the page's
    `run` and `t` on). Viser 1.1 keeps each client's websockets connection, with its request, in
    its WebSocket server; there is no public accessor, so this reads it and gives {} if it moved."""
    try:
        conn = server._websock_server._live_connections.get(client.client_id)
        path = conn.request.path if conn is not None and conn.request is not None else ""
    except AttributeError:
        return {}
    return {k: v[0] for k, v in parse_qs(urlsplit(path).query).items() if v}


class LiveScene:
    def __init__(self, store, manager, jobs=None, settings=None, *, operator_token: str | None = None,
                 host: str = "127.0.0.1", port: int | None = None, editor: bool = True,
                 render_hz: float = 30.0, plot_hz: float = 10.0, plot_window_s: float = 10.0,
                 render_unwatched: bool = False, studies=None):
        self.store, self.manager, self.jobs, self.settings = store, manager, jobs, settings
        self.operator_token = operator_token if operator_token is not None else getattr(settings, "operator_token", None)
        self.host = host
        self.requested_port = int(port if port is not None else getattr(settings, "viser_port", 8081))
        self.with_editor = editor
        self.render_hz, self.plot_hz, self.plot_window_s = float(render_hz), float(plot_hz), float(plot_window_s)
        # False: the scene is drawn only while a browser watches (the server's GIL serves the API).
        self.render_unwatched = bool(render_unwatched)
        self.server = None
        self.editor = None
        self.robot = None
        self.port: int | None = None
        self.vehicle = VehicleParams()
        self.default_v_max = Params().mpc.bounds.v_max

        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sub = None
        self.stats = {"messages": 0, "samples": 0, "renders": 0, "plot_updates": 0, "errors": 0}

        # shown track
        self.track_id: int | None = None
        self.track = None
        self._raceline_id: int | None = None
        self._track_updated: str | None = None
        self._track_labels: dict[str, int] = {}
        self._suppress_track_cb = False
        # followed run
        self.follow: int | None = None  # None: the newest running run
        self.run_id: int | None = None
        self._heard = 0.0  # wall time of the followed run's last message
        self.run_row: dict | None = None
        self.run_final: dict | None = None
        self.laps: list[dict] = []
        self.lap = None
        self.latest: dict | None = None
        self._pose_dirty = False
        self._plot_dirty = False
        self.wheel_angle = 0.0
        self._last_t: float | None = None
        self._samples: deque = deque(maxlen=4000)
        self.trail: LtrTrail | None = None  # made with the server (start)
        self._arrows = None
        self._horizon = None
        self._horizon_pts: np.ndarray | None = None
        self._horizon_dirty = False
        self.control = RunControl(manager, self.operator_token, self.default_v_max,
                                  shown_track=lambda: self.track_id, followed_run=lambda: self.run_id,
                                  on_started=self._follow_started, token_source=token_source(settings),
                                  estop_requires_token=getattr(settings, "estop_requires_token", False),
                                  studies=studies)  # the E-stop stops studies too
        self.replays: dict[int, ReplayPanel] = {}  # client id -> that browser's replay

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "LiveScene":
        import viser

        from server.reports.robot_view import RobotView

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, label="rollrace live view",
                                        verbose=False)
        self.port = self.server.get_port()
        self._build_scene()
        self.robot = RobotView(self.server.scene, "/robot")
        self.robot.pose(0.0, 0.0, 0.0, 0.0)
        self.trail = LtrTrail(self.server.scene)
        self._build_gui()
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        tracks = self.store.list_tracks()
        if tracks:
            self.show_track(tracks[0]["id"])
        self._refresh_lists()
        if self.with_editor:
            from webui.editor import TrackEditor

            editor_port = 0 if self.requested_port == 0 else self.port + 1  # 0: any free port
            self.editor = TrackEditor(self.store, self.jobs, self.settings, host=self.host, port=editor_port,
                                      on_saved=lambda _t: self._refresh_lists(), operator_token=self.operator_token)
            self.editor.start()
        self._sub = self.manager.subscribe(None)
        self._stop.clear()
        self._thread = threading.Thread(target=self._loop, name="live-scene", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._sub is not None:
            self._sub.close()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        if self.editor is not None:
            self.editor.stop()
        if self.server is not None:
            self.server.stop()

    @property
    def editor_port(self) -> int | None:
        return None if self.editor is None else self.editor.port

    def upstream_port(self, name: str = "live") -> int | None:
        """The local port of a Viser server: "live" (this scene) or "editor" (used by webui.proxy)."""
        return self.port if name == "live" else self.editor_port if name == "editor" else None

    # --- static scene and panel ---------------------------------------------------------------

    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        self._grid = scene.add_grid("/ground", width=20.0, height=20.0, plane="xy", cell_size=0.5,
                                    section_size=1.0, cell_color=(210, 210, 215), section_color=(170, 170, 180),
                                    position=(0.0, 0.0, -0.002))

    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False,
                            show_share_button=False)
        # the page is /viser/: ../ is the dashboard
        gui.add_markdown("**rollrace live view** · [← dashboard](../) · [track editor](editor/)")
        with gui.add_folder("Track and run"):
            self._track_dd = gui.add_dropdown("Track", ["(no tracks)"], initial_value="(no tracks)")
            self._run_dd = gui.add_dropdown("Follow", [AUTO], initial_value=AUTO)
            self._status = gui.add_markdown("_no run yet_")
        self._control_folder = gui.add_folder("Control")
        with gui.add_folder("Roll theta vs theta*"):
            self._readout = gui.add_html(self._readout_html(None))
            self._roll_plot = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2), np.zeros(2)),
                series=({"label": "t [s]"}, {"label": "theta [deg]", "stroke": "#1f77b4", "width": 2},
                        {"label": "theta* [deg]", "stroke": "#d62728", "width": 2, "dash": (6.0, 4.0)}),
                scales={"x": {"time": False}}, height=150, aspect=2.0)
        self._plots = {}
        with gui.add_folder("Telemetry"):
            for key, (title, _, yrange) in PLOT_SERIES.items():
                scales: dict[str, Any] = {"x": {"time": False}}
                if yrange is not None:
                    scales["y"] = {"auto": False, "range": yrange}
                self._plots[key] = gui.add_uplot(
                    data=(np.zeros(2), np.zeros(2)),
                    series=({"label": "t [s]"}, {"label": title, "stroke": "#2b6cb0", "width": 1.5}),
                    title=title, scales=scales, height=120, aspect=2.5)
        with gui.add_folder("Legend"):
            self._speed_legend = gui.add_html(legend_html("raceline speed", SPEED_STOPS, 0.0, self.default_v_max, "m/s"))
            gui.add_html(legend_html("trail |LTR| (1: wheel lift-off)", LTR_STOPS, 0.0, 1.0))
            self._notes = gui.add_markdown(self._notes_md())

        @self._track_dd.on_update
        def _(_event) -> None:
            if self._suppress_track_cb:
                return
            tid = self._track_labels.get(self._track_dd.value)
            if tid is not None and tid != self.track_id:
                self.show_track(tid)

        @self._run_dd.on_update
        def _(_event) -> None:
            value = self._run_dd.value
            self.set_follow(None if value == AUTO else int(value.split()[0].lstrip("#")))

    def _notes_md(self) -> str:
        loads = "per-wheel load arrows (length: load / (m g / 4), red near lift-off)"
        if self.latest is not None and self.latest.get("load_fr") is None:
            loads = "wheel loads: not reported by this plant (bicycle)"
        horizon = ("MPC horizon: magenta" if self._horizon_pts is not None
                   else "MPC horizon: not in the telemetry")
        return f"<small>{loads}<br>{horizon}</small>"

    # --- per-browser run control (webui.run_control) ---------------------------------------------

    def _on_connect(self, client) -> None:
        if self.track is not None:
            self._frame_camera(client)
        self.control.add_panel(client, self._control_folder)
        query = client_query(self.server, client)
        # above Control: a replay opened by its URL is what that browser came for
        replay = ReplayPanel(self, client, order=self._control_folder.order - 0.5, expand="run" in query)
        self.replays[client.client_id] = replay
        if "run" in query:
            try:
                replay.open(int(query["run"]), float(query["t"]) if "t" in query else None)
            except Exception as exc:  # noqa: BLE001 - a bad ?run= / ?t=, no such run, store errors: said in the panel
                replay.msg.content = f"**cannot replay {esc(query['run'])}: {esc(str(exc))}**"

    def _on_disconnect(self, client) -> None:
        self.control.forget(client.client_id)
        self.replays.pop(client.client_id, None)

    def _follow_started(self, run: dict) -> None:
        with self._lock:  # the operator watches the run just started
            self.follow = None
            self._switch(run["id"])

    def check_token(self, given: str | None) -> bool:
        return self.control.check_token(given)

    def start_run(self, token: str | None, plant: str, roll: bool, laps: int, v_max: float | None = None,
                  realtime: bool = True, track_id: int | None = None) -> dict:
        """Start a run on the shown track and follow it (RunControl.start_run)."""
        return self.control.start_run(token, plant, roll, laps, v_max, realtime, track_id)

    def stop_run(self, token: str | None, run_id: int | None = None) -> dict:
        return self.control.stop_run(token, run_id)

    def estop(self, token: str | None) -> list[int]:
        return self.control.estop(token)

    # --- track ----------------------------------------------------------------------------------

    def show_track(self, track_id: int) -> bool:
        """Draw a stored track and its stored raceline; False (and a message) if it cannot be built."""
        row = self.store.get_track(track_id)
        if row is None:
            return False
        scene = self.server.scene
        try:
            trk = track_from_dict(row["data"], name=row["name"])
        except TrackError as exc:
            self._status.content = f"track #{track_id} cannot be drawn: {esc(str(exc))}"
            return False
        with self._lock:
            reframe = track_id != self.track_id
            self.track_id, self.track, self._track_updated = track_id, trk, row.get("updated_at")
            lines = track_lines(trk)
            with self.server.atomic():
                scene.add_line_segments("/track/center", lines["center"], CENTER_RGB, thickness=0.01)
                scene.add_line_segments("/track/left", lines["left"], TRACK_RGB, thickness=0.03)
                scene.add_line_segments("/track/right", lines["right"], TRACK_RGB, thickness=0.03)
                left, right = trk.boundaries()
                start = np.array([[[left[0, 0], left[0, 1], 0.005], [right[0, 0], right[0, 1], 0.005]]], np.float32)
                scene.add_line_segments("/track/start", start, START_RGB, thickness=0.05)
                self._draw_raceline()
                lo = np.min(np.vstack(trk.boundaries()), axis=0)
                hi = np.max(np.vstack(trk.boundaries()), axis=0)
                size = float(np.max(hi - lo)) + 4.0
                self._grid.width = self._grid.height = math.ceil(size)
                self._grid.position = (float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1])), -0.002)
            label = self._label(row)
            if label in self._track_labels and self._track_dd.value != label:
                self._suppress_track_cb = True
                try:
                    self._track_dd.value = label
                finally:
                    self._suppress_track_cb = False
        if reframe:
            pos, look = track_view(trk)
            self.server.initial_camera.position = tuple(pos)
            self.server.initial_camera.look_at = tuple(look)
            for client in self.server.get_clients().values():
                self._frame_camera(client)
        return True

    def _frame_camera(self, client) -> None:
        pos, look = track_view(self.track)
        try:
            with client.atomic():
                client.camera.position = tuple(pos)
                client.camera.look_at = tuple(look)
        except Exception:  # noqa: BLE001 - a client that has not reported its camera yet
            pass

    def _raceline_fits(self, raceline_row: dict) -> bool:
        track_row = self.store.get_track(self.track_id)
        return track_row is not None and stored_raceline_fits(track_row, raceline_row)

    def _draw_raceline(self) -> None:
        row = self.store.get_raceline(self.track_id) if self.track_id is not None else None
        scene = self.server.scene
        if row is None or not self._raceline_fits(row):
            # None, or a raceline of other geometry (the racelines service's check): not drawn.
            self._raceline_id = None if row is None else row["id"]
            scene.remove_by_name("/track/raceline")
            return
        d = row["data"]
        x, y, v = (np.asarray(d[k], float) for k in ("x", "y", "v"))
        # the editor's legend: a scale never stretched over a few cm/s (webui.track_design.speed_range)
        self._speed_legend.content, v_lo, v_hi = raceline_legend(v, row.get("lap_time_s") or float("nan"))
        scene.add_line_segments("/track/raceline", polyline_segments(x, y, 0.006),
                                segment_colors(speed_colors(v, v_lo, v_hi)), thickness=0.07)
        self._raceline_id = row["id"]

    @staticmethod
    def _label(row: dict) -> str:
        return f"{row['name']} (#{row['id']})"

    def _refresh_lists(self) -> None:
        """Track and run dropdowns from the store / run manager; an edited track or a new
        raceline of the shown track is redrawn."""
        with self._lock:
            self._refresh_lists_locked()

    def _refresh_lists_locked(self) -> None:
        rows = self.store.list_tracks()
        labels = {self._label(r): r["id"] for r in rows}
        if labels and list(labels) != list(self._track_labels):
            self._track_labels = labels
            current = next((lbl for lbl, tid in labels.items() if tid == self.track_id), next(iter(labels)))
            self._suppress_track_cb = True
            try:
                self._track_dd.options = list(labels)
                self._track_dd.value = current
            finally:
                self._suppress_track_cb = False
            if self.track_id not in labels.values():
                self.show_track(labels[current])
        shown = next((r for r in rows if r["id"] == self.track_id), None)
        if shown is not None and shown.get("updated_at") != self._track_updated:
            self.show_track(shown["id"])  # edited (e.g. in the track editor) since it was drawn
        if self.track_id is not None:
            row = self.store.get_raceline(self.track_id)
            if (row or {}).get("id") != self._raceline_id:
                with self._lock:
                    self._draw_raceline()
        active = sorted(self.manager.active_ids(), reverse=True)
        options = [AUTO] + [f"#{r}" for r in active]
        if self.follow is not None and f"#{self.follow}" not in options:
            options.append(f"#{self.follow}")
        if tuple(options) != tuple(self._run_dd.options):
            value = self._run_dd.value
            self._run_dd.options = options
            if value in options:
                self._run_dd.value = value

    # --- following runs -------------------------------------------------------------------------

    def set_follow(self, run_id: int | None) -> None:
        with self._lock:
            self.follow = run_id
            if run_id is not None and run_id != self.run_id:
                self._switch(run_id)

    def _accept(self, rid: int) -> bool:
        if self.follow is not None:
            if rid != self.follow:
                return False
            if rid != self.run_id:
                self._switch(rid)
            return True
        if rid == self.run_id:
            self._heard = time.monotonic()
            return True
        silent = time.monotonic() - self._heard > SILENT_S
        if self.run_id is None or self.run_final is not None or rid > self.run_id or silent:
            self._switch(rid)
            return True
        return False

    def _switch(self, rid: int) -> None:
        self.run_id, self.run_final, self.laps, self.lap = rid, None, [], None
        self._heard = time.monotonic()
        self.latest, self._last_t, self.wheel_angle = None, None, 0.0
        self._samples.clear()
        self.trail.clear()
        self._horizon_pts, self._horizon_dirty = None, True
        try:
            self.run_row = self.store.get_run(rid)
        except Exception:  # noqa: BLE001
            self.run_row = None
        if self.run_row is not None and self.run_row.get("track_id") not in (None, self.track_id):
            self.show_track(self.run_row["track_id"])
        self._plot_dirty = True
        self._update_status()

    def handle(self, msg: dict) -> None:
        """One live message ({"type": "status" | "sample" | "lap" | "final" | "plan", "run_id", ...})."""
        kind, rid = msg.get("type"), msg.get("run_id")
        if rid is None:
            return
        with self._lock:
            self.stats["messages"] += 1
            if kind == "sample":
                if self._accept(rid):
                    self._on_sample(msg.get("sample") or {}, msg.get("lap"))
            elif kind == "status":
                if msg.get("status") == "running":
                    self._accept(rid)
            elif kind == "plan":
                if rid == self.run_id and "x" in msg and "y" in msg:
                    self._horizon_pts = np.column_stack([np.asarray(msg["x"], float), np.asarray(msg["y"], float)])
                    self._horizon_dirty = True
            elif rid == self.run_id:
                if kind == "lap":
                    self.laps.append(msg.get("lap") or {})
                    self._update_status()
                elif kind == "final":
                    self.run_final = msg
                    self._update_status()

    def _on_sample(self, s: dict, lap) -> None:
        t = s.get("t")
        v = s.get("v") or 0.0
        if t is not None and self._last_t is not None and 0.0 < t - self._last_t < 1.0:
            self.wheel_angle = (self.wheel_angle + v / self.robot.geom.wheel_radius * (t - self._last_t)) % (2 * math.pi)
        self._last_t = t
        had_loads = self.latest is not None and self.latest.get("load_fr") is not None
        self.latest, self.lap = s, lap
        if (s.get("load_fr") is not None) != had_loads or len(self._samples) == 0:
            self._notes.content = self._notes_md()
        self._pose_dirty = self._plot_dirty = True
        self.stats["samples"] += 1
        if t is not None:
            self._samples.append(tuple(float(s.get(k) or 0.0) for k in
                                       ("t", "ltr", "a_y", "v", "solve_ms", "theta", "theta_star", "lean_target")))
        x, y = s.get("x"), s.get("y")
        if x is None or y is None:
            return
        self.trail.add(float(x), float(y), float(s.get("ltr") or 0.0))

    def _update_status(self) -> None:
        if self.run_id is None:
            self._status.content = "_no run yet_"
            return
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
            lines.append("live")
        self._status.content = "  \n".join(lines)

    # --- drawing --------------------------------------------------------------------------------

    def _draw_arrows(self, s: dict) -> None:
        loads = [s.get(f"load_{w}") for w in WHEELS]
        if any(v is None for v in loads):
            if self._arrows is not None:
                self._arrows.visible = False
            return
        nominal = self.robot.mass_kg * self.vehicle.g / 4.0
        share = np.asarray(loads, float) / nominal
        psi = float(s.get("psi") or 0.0)
        out = np.array([-math.sin(psi), math.cos(psi), 0.0])
        side = np.array([-1.0, 1.0, -1.0, 1.0])[:, None]  # FR, FL, RR, RL: left positive
        base = self.robot.wheel_contacts + 0.09 * side * out + np.array([0.0, 0.0, 0.01])
        tip = base + np.column_stack([np.zeros(4), np.zeros(4), 0.3 * np.clip(share, 0.0, 3.0)])
        pts = np.stack([base, tip], axis=1).astype(np.float32)
        colors = ltr_colors(np.clip(1.0 - share, 0.0, 1.0))  # 1 - load share: red when a wheel unloads
        if self._arrows is None:
            self._arrows = self.server.scene.add_arrows("/loads", pts, colors, shaft_radius=0.012,
                                                        head_radius=0.03, head_length=0.05)
        else:
            self._arrows.points = pts
            self._arrows.colors = colors
            self._arrows.visible = True

    def _draw_horizon(self) -> None:
        if not self._horizon_dirty:
            return
        self._horizon_dirty = False
        scene = self.server.scene
        p = self._horizon_pts
        if p is None or len(p) < 2:
            scene.remove_by_name("/mpc/horizon")
            self._horizon = None
            return
        seg = polyline_segments(p[:, 0], p[:, 1], 0.05, closed=False)
        if self._horizon is None:
            self._horizon = scene.add_line_segments("/mpc/horizon", seg, HORIZON_RGB, thickness=0.03)
            self._notes.content = self._notes_md()
        else:
            self._horizon.points = seg
            self._horizon.colors = np.broadcast_to(np.asarray(HORIZON_RGB, np.uint8), seg.shape).copy()

    def render(self) -> bool:
        """Send what changed since the last render: robot pose, trail, load arrows, horizon."""
        with self._lock:
            s = self.latest
            if not (self._pose_dirty or self.trail.dirty or self._horizon_dirty):
                return False
            with self.server.atomic():
                if self._pose_dirty and s is not None and s.get("x") is not None:
                    self.robot.pose(float(s["x"]), float(s["y"]), float(s.get("psi") or 0.0),
                                    float(s.get("theta") or 0.0), self.wheel_angle)
                    self._draw_arrows(s)
                self.trail.draw()
                self._draw_horizon()
            self._pose_dirty = False
            self.stats["renders"] += 1
            return True

    def _readout_html(self, s: dict | None) -> str:
        def deg(key):
            v = None if s is None else s.get(key)
            return "–" if v is None else f"{math.degrees(v):+.1f}°"

        def num(key, fmt):
            v = None if s is None else s.get(key)
            return "–" if v is None else format(v, fmt)

        cell = "padding:1px 8px 1px 0"
        return ("<table style='font-size:0.85em;width:100%'>"
                f"<tr><td style='{cell}'>roll θ</td><td><b>{deg('theta')}</b></td>"
                f"<td style='{cell}'>θ*</td><td><b>{deg('theta_star')}</b></td></tr>"
                f"<tr><td style='{cell}'>lean target</td><td>{deg('lean_target')}</td>"
                f"<td style='{cell}'>LTR</td><td><b>{num('ltr', '+.3f')}</b></td></tr>"
                f"<tr><td style='{cell}'>v</td><td>{num('v', '.2f')} m/s</td>"
                f"<td style='{cell}'>a_y</td><td>{num('a_y', '+.2f')} m/s²</td></tr>"
                f"<tr><td style='{cell}'>t</td><td>{num('t', '.2f')} s</td>"
                f"<td style='{cell}'>solve</td><td>{num('solve_ms', '.1f')} ms</td></tr>"
                # The loop's own timing (controller.loop): how late the tick ran, how old the plan is.
                f"<tr><td style='{cell}'>late</td><td>{num('lateness_ms', '.2f')} ms</td>"
                f"<td style='{cell}'>plan age</td><td>{num('plan_age_ms', '.0f')} ms</td></tr></table>")

    def update_plots(self) -> bool:
        """uPlot data (the last `plot_window_s` of simulated time, <= 300 points) and readouts."""
        with self._lock:
            if not self._plot_dirty:
                return False
            self._plot_dirty = False
            data = np.asarray(self._samples, dtype=float).reshape(-1, 8)
            s = self.latest
        if len(data):
            data = data[data[:, 0] >= data[-1, 0] - self.plot_window_s]
            data = data[:: max(1, len(data) // 300)]
        if len(data) < 2:
            data = np.zeros((2, 8))
        t = data[:, 0].copy()
        cols = {"ltr": 1, "a_y": 2, "v": 3, "solve_ms": 4}
        with self.server.atomic():
            for key, handle in self._plots.items():
                handle.data = (t, data[:, cols[key]].copy())
            self._roll_plot.data = (t, np.degrees(data[:, 5]), np.degrees(data[:, 6]))
            self._readout.content = self._readout_html(s)
        self.stats["plot_updates"] += 1
        return True

    @property
    def trail_segments(self) -> int:
        return 0 if self.trail is None else self.trail.segments

    # --- the thread -----------------------------------------------------------------------------

    def _loop(self) -> None:
        render_dt, plot_dt, refresh_dt = 1.0 / self.render_hz, 1.0 / self.plot_hz, 2.0
        now = time.monotonic()
        next_render, next_plot, next_refresh = now, now, now + refresh_dt
        sub = self._sub
        failures = FailureLog(log, "live scene update")
        while not self._stop.is_set():
            try:
                wait = max(0.0, min(next_render, next_plot) - time.monotonic())
                msg = sub.get_sync(wait)
                n = 0
                while msg is not None and n < 5000:
                    self.handle(msg)
                    n += 1
                    msg = sub.get_nowait()
                if msg is not None:
                    self.handle(msg)
                if sub.ended:
                    break
                now = time.monotonic()
                # Nobody watching: the dirty flags wait for the first client instead (rendering
                # for no one held the GIL ~3 % of the time and showed in the API's p99).
                watched = self.render_unwatched or bool(self.server.get_clients())
                if now >= next_render:
                    if watched:
                        self.render()
                    next_render = max(next_render + render_dt, now)
                if now >= next_plot:
                    if watched:
                        self.update_plots()
                    next_plot = max(next_plot + plot_dt, now)
                for replay in list(self.replays.values()):
                    replay.tick(now)
                if now >= next_refresh:
                    self._refresh_lists()
                    replays = list(self.replays.values())
                    if replays:  # one read of the runs for every browser's replay list
                        rows = self.store.list_runs(limit=RUNS_LISTED)
                        for replay in replays:
                            replay.refresh_runs(rows)
                    next_refresh = now + refresh_dt
                failures.ok()
            except Exception as exc:  # noqa: BLE001 - the view must outlive any one bad message
                self.stats["errors"] += 1
                failures.failed(exc)
                time.sleep(0.05)
