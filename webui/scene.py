"""Live view (Viser): the robot, the track, the raceline by speed and the LTR overlays of a run.

`LiveScene(reads, tracks, manager, jobs, settings, operator_token=token)` is the view of a
`webui.live_model.LiveModel` (`scene.model`: which run it follows and that run's state, folded
from the run manager's messages). It owns one `viser.ViserServer` bound to 127.0.0.1 (port
`settings.viser_port`, or the next free one: read `scene.port`) and, unless `editor=False`, the
track editor's own server (`webui.editor.TrackEditor`, `scene.editor_port`). It reads through
`reads` (`server.services.reads.Reads`) and the editor saves through `tracks`
(`server.services.tracks.TrackService`); it holds no Store. `start()` builds the scene and the
panel (`webui.live_panel.LivePanel`, `scene.panel`) and starts one thread that reads
`manager.subscribe(None)` (every run's messages), folds them into the model and draws what
changed: the robot pose at `render_hz` (30 Hz), the plots and readouts at `plot_hz` (10 Hz).
Viser handles are thread-safe (every property write goes through the server's locked message
buffer), so the thread writes them directly.

What is drawn:
- the selected track (dropdown of stored tracks): centerline, both boundaries, the start
  line; its stored raceline colored by speed, with a legend;
- the followed run: the Go2-W posed from each sample (`server.reports.robot_view.RobotView`:
  base x, y, psi, roll theta, legs leaned, wheels spun by v / r), a trail colored by |LTR|
  (`webui.trail`), per-wheel load arrows when the plant reports `load_fr..load_rl`, the MPC's
  predicted horizon from the run's `{"type": "plan", "x": [...], "y": [...]}` messages (10 Hz),
  roll theta vs theta* side by side (readout and a uPlot), uPlots of LTR, a_y, v and solve time.
- lit without viser's default environment map (`server.reports.lighting`: with it the canvas
  stayed faint for seconds on software WebGL); colors and a legend that tell the layers apart
  (`webui.live_layers`);
- per browser: the camera mode (`webui.camera`: follow the robot, by default, top-down, free);
  run control (`webui.run_control`: plant, roll ON/OFF, laps, v_max, Start, Stop,
  E-stop), unlocked only by the operator token typed into that browser's (masked) token field;
  the replay of a finished run (`webui.replay`: timeline, play/pause, speed), opened from its
  folder or by the page URL `/viser/?run=ID&t=12.3` (`webui.proxy.client_query` reads it); a
  replaying browser's "Track and run" box names the replayed run, its camera follows it.
"""

from __future__ import annotations

import logging
import threading
import time

from controller.params import Params, VehicleParams
from controller.track.geometry import TrackError, track_from_dict
from server.errors import FailureLog
from server.reports.draw import esc, track_view
from server.services.racelines import stored_raceline_fits
from server.services.reads import Reads
from server.settings import Settings
from server.reports.lighting import light_scene
from webui.camera import CameraMode
from webui.live_layers import Horizon, LoadArrows, draw_raceline, draw_track
from webui.live_model import LiveModel
from webui.live_panel import LivePanel
from webui.proxy import client_query
from webui.replay import RUNS_LISTED, ReplayPanel
from webui.run_control import RunControl
from webui.secret_field import token_source
from webui.trail import LtrTrail

log = logging.getLogger("rollrace.webui")


class LiveScene:
    def __init__(self, reads: Reads, tracks, manager, jobs=None, settings: Settings | None = None, *,
                 operator_token: str | None = None, host: str = "127.0.0.1", port: int | None = None, editor: bool = True,
                 render_hz: float = 30.0, plot_hz: float = 10.0, plot_window_s: float = 10.0,
                 render_unwatched: bool = False, studies=None):
        settings = settings if settings is not None else Settings.defaults()
        self.reads, self.tracks, self.manager, self.jobs, self.settings = reads, tracks, manager, jobs, settings
        self.operator_token = operator_token if operator_token is not None else settings.operator_token
        self.host = host
        self.requested_port = int(port if port is not None else settings.viser_port)
        self.with_editor = editor
        self.render_hz, self.plot_hz, self.plot_window_s = float(render_hz), float(plot_hz), float(plot_window_s)
        # False: the scene is drawn only while a browser watches (the server's GIL serves the API).
        self.render_unwatched = bool(render_unwatched)
        self.server = None
        self.editor = None
        self.robot = None
        self.panel: LivePanel | None = None
        self.port: int | None = None
        self.vehicle = VehicleParams()
        self.default_v_max = Params().mpc.bounds.v_max

        self.model = LiveModel(reads, on_switch=self._on_switch)
        self._lock = self.model.lock  # one lock: the model's state and what is drawn of it
        self._drawn = dict(self.model.changed)  # the model's change counts as last drawn
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._sub = None
        self.stats = self.model.stats  # messages, samples (the model's) and the drawing's counts
        self.stats.update({"renders": 0, "plot_updates": 0, "errors": 0})

        # shown track
        self.track_id: int | None = None
        self.track = None
        self._raceline_id: int | None = None
        self._track_updated: str | None = None
        self.trail: LtrTrail | None = None  # the drawn layers: made with the server (start)
        self.arrows: LoadArrows | None = None
        self.horizon: Horizon | None = None
        self.control = RunControl(manager, self.operator_token, self.default_v_max,
                                  shown_track=lambda: self.track_id, followed_run=lambda: self.model.run_id,
                                  on_started=lambda run: self.model.follow_started(run["id"]),
                                  token_source=token_source(settings),
                                  estop_requires_token=settings.estop_requires_token,
                                  studies=studies)  # the E-stop stops studies too
        self.replays: dict[int, ReplayPanel] = {}  # client id -> that browser's replay
        self.cameras: dict[int, CameraMode] = {}  # client id -> that browser's camera mode (webui.camera)

    @property
    def run_id(self) -> int | None:
        """The followed run (the model's)."""
        return self.model.run_id

    @property
    def latest(self) -> dict | None:
        """The followed run's latest sample (the model's)."""
        return self.model.latest

    # --- lifecycle ----------------------------------------------------------------------------

    def start(self) -> "LiveScene":
        import viser

        from server.reports.robot_view import RobotView

        self.server = viser.ViserServer(host=self.host, port=self.requested_port, label="rollrace live view",
                                        verbose=False)
        self.port = self.server.get_port()
        scene = self.server.scene
        scene.set_up_direction("+z")
        light_scene(scene)  # no environment map: the canvas shows at once (server.reports.lighting)
        self._grid = scene.add_grid("/ground", width=20.0, height=20.0, plane="xy", cell_size=0.5,
                                    section_size=1.0, cell_color=(210, 210, 215), section_color=(170, 170, 180),
                                    position=(0.0, 0.0, -0.002))
        self.robot = RobotView(scene, "/robot")
        self.robot.pose(0.0, 0.0, 0.0, 0.0)
        self.model.wheel_radius_m = self.robot.geom.wheel_radius
        self.trail, self.horizon = LtrTrail(scene), Horizon(scene)
        self.arrows = LoadArrows(scene, self.robot, self.vehicle.g)
        self.panel = LivePanel(self.server.gui, self.default_v_max, on_track=self._pick_track,
                               on_follow=self.model.set_follow)
        self.panel.show_text(self.model.status_md(), self.model.notes_md())
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        tracks = self.reads.list_tracks()
        if tracks:
            self.show_track(tracks[0]["id"])
        self._refresh_lists()
        if self.with_editor:
            from webui.editor import TrackEditor

            editor_port = 0 if self.requested_port == 0 else self.port + 1  # 0: any free port
            self.editor = TrackEditor(self.reads, self.tracks, self.jobs, self.settings, host=self.host,
                                      port=editor_port, on_saved=lambda _t: self._refresh_lists(),
                                      operator_token=self.operator_token)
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

    # --- per-browser run control (webui.run_control) and replay ----------------------------------

    def _on_connect(self, client) -> None:
        camera = CameraMode(client, self.panel.track_folder, lambda: self.track, order=self.panel.box_end)
        self.cameras[client.client_id] = camera
        camera.frame_track()
        with self._lock:
            s = self.model.latest
            if s is not None and s.get("x") is not None:  # follow: straight to the live robot
                camera.robot_at(float(s["x"]), float(s["y"]), float(s.get("psi") or 0.0))
        self.control.add_panel(client, self.panel.control_folder)
        query = client_query(self.server, client)
        # above Control: a replay opened by its URL is what that browser came for
        replay = ReplayPanel(self.reads, client, order=self.panel.control_folder.order - 0.5, expand="run" in query,
                             run_box=(self.panel.track_folder, self.panel.box_top), camera=camera)
        self.replays[client.client_id] = replay
        if "run" in query:
            try:
                replay.open(int(query["run"]), float(query["t"]) if "t" in query else None)
            except Exception as exc:  # noqa: BLE001 - a bad ?run= / ?t=, no such run, store errors: said in the panel
                replay.msg.content = f"**cannot replay {esc(query['run'])}: {esc(str(exc))}**"

    def _on_disconnect(self, client) -> None:
        self.control.forget(client.client_id)
        self.replays.pop(client.client_id, None)
        self.cameras.pop(client.client_id, None)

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

    # --- the model's runs -----------------------------------------------------------------------

    def handle(self, msg: dict) -> None:
        """One live message: into the model, and the status and notes shown at once."""
        with self._lock:
            self.model.handle(msg)
            self._show_text()

    def set_follow(self, run_id: int | None) -> None:
        self.model.set_follow(run_id)

    def _on_switch(self, row: dict | None) -> None:
        """The model follows another run (under its lock): its track shown, its status."""
        if self.server is None:
            return
        if row is not None and row.get("track_id") not in (None, self.track_id):
            self.show_track(row["track_id"])
        self._show_text()

    def _show_text(self) -> None:
        if self.panel is None or self.model.changed["text"] == self._drawn["text"]:
            return
        self._drawn["text"] = self.model.changed["text"]
        self.panel.show_text(self.model.status_md(), self.model.notes_md())

    # --- track ----------------------------------------------------------------------------------

    def _pick_track(self, track_id: int) -> None:
        if track_id != self.track_id:
            self.show_track(track_id)

    def show_track(self, track_id: int) -> bool:
        """Draw a stored track and its stored raceline; False (and a message) if it cannot be built."""
        row = self.reads.get_track(track_id)
        if row is None:
            return False
        scene = self.server.scene
        try:
            trk = track_from_dict(row["data"], name=row["name"])
        except TrackError as exc:
            self.panel.status.content = f"track #{track_id} cannot be drawn: {esc(str(exc))}"
            return False
        with self._lock:
            reframe = track_id != self.track_id
            self.track_id, self.track, self._track_updated = track_id, trk, row.get("updated_at")
            with self.server.atomic():
                draw_track(scene, self._grid, trk)
                self._draw_raceline(row)
            self.panel.select_track(row)
        if reframe:
            pos, look = track_view(trk)
            self.server.initial_camera.position = tuple(pos)
            self.server.initial_camera.look_at = tuple(look)
            for camera in list(self.cameras.values()):
                camera.frame_track()
        return True

    def _draw_raceline(self, track_row: dict) -> None:
        row = self.reads.get_raceline(track_row["id"])
        # None, or a raceline of other geometry (the racelines service's check): not drawn.
        fits = row is not None and stored_raceline_fits(track_row, row)
        legend = draw_raceline(self.server.scene, row if fits else None)
        if legend is not None:
            self.panel.speed_legend.content = legend
        self._raceline_id = None if row is None else row["id"]

    def _refresh_lists(self) -> None:
        """Track and run dropdowns from the reads and the run manager; an edited track or a new
        raceline of the shown track is redrawn."""
        with self._lock:
            rows = self.reads.list_tracks()
            picked = self.panel.set_tracks(rows, self.track_id)
            if picked is not None and picked != self.track_id:
                self.show_track(picked)
            shown = next((r for r in rows if r["id"] == self.track_id), None)
            if shown is not None and shown.get("updated_at") != self._track_updated:
                self.show_track(shown["id"])  # edited (e.g. in the track editor) since it was drawn
            elif shown is not None and (self.reads.get_raceline(shown["id"]) or {}).get("id") != self._raceline_id:
                self._draw_raceline(shown)
            self.panel.set_runs(list(self.manager.active_ids()), self.model.follow)

    # --- drawing --------------------------------------------------------------------------------

    def render(self) -> bool:
        """Send what changed since the last render: robot pose, trail, load arrows, horizon."""
        with self._lock:
            m, seen = self.model, self._drawn
            pose, horizon = m.changed["pose"] != seen["pose"], m.changed["horizon"] != seen["horizon"]
            if not (pose or horizon or self.trail.dirty(m.trail)):
                return False
            s = m.latest
            with self.server.atomic():
                if pose and s is not None and s.get("x") is not None:
                    self.robot.pose(float(s["x"]), float(s["y"]), float(s.get("psi") or 0.0),
                                    float(s.get("theta") or 0.0), m.wheel_angle)
                    self.arrows.draw(s)
                self.trail.draw(m.trail)
                if horizon:
                    self.horizon.draw(m.horizon)
            if pose and s is not None and s.get("x") is not None:  # each browser's own camera
                self._follow(float(s["x"]), float(s["y"]), float(s.get("psi") or 0.0))
            seen["pose"], seen["horizon"] = m.changed["pose"], m.changed["horizon"]
            self.stats["renders"] += 1
            return True

    def _follow(self, x: float, y: float, psi: float) -> None:
        """Each browser in follow mode looks at the live robot, but one that replays a run (its
        replay moves its camera)."""
        for cid, camera in list(self.cameras.items()):
            replay = self.replays.get(cid)
            if replay is None or replay.samples is None:
                camera.robot_at(x, y, psi)

    def update_plots(self) -> bool:
        """uPlot data (the last `plot_window_s` of simulated time, <= 300 points) and readouts."""
        with self._lock:
            if self.model.changed["plot"] == self._drawn["plot"]:
                return False
            self._drawn["plot"] = self.model.changed["plot"]
            data, s = self.model.plot_data(self.plot_window_s), self.model.latest
        with self.server.atomic():
            self.panel.show_plots(data, s)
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
                # Nobody watching: the model's counts wait for the first client instead (rendering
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
                        rows = self.reads.list_runs(limit=RUNS_LISTED)
                        for replay in replays:
                            replay.refresh_runs(rows)
                    next_refresh = now + refresh_dt
                failures.ok()
            except Exception as exc:  # noqa: BLE001 - the view must outlive any one bad message
                self.stats["errors"] += 1
                failures.failed(exc)
                time.sleep(0.05)
