"""Replay of a finished run in the live view, per browser: a timeline over the stored samples.

`ReplayPanel(reads, client, order)` adds a "Replay" folder to one browser's panel: a finished
run (dropdown), a slider over the run's t, Play/Pause, a speed (0.25x-4x), a readout of the
sample at t (roll in degrees), and a plot of roll theta vs theta* [deg] over the 10 s up to t.
In that browser's own scene (`client.scene`) it draws the Go2-W posed from the sample at t
and its trail up to t colored by |LTR|; the live robot, trail and overlays are hidden for that
browser meanwhile ("Back to live" shows them again).

The sample shown at t is the last stored sample with sample t <= t (no interpolation), so what
the page shows is a row of the run's CSV. `?run=ID&t=12.3` on the live view's URL opens a
replay there (webui.proxy hands the query over; `LiveScene` calls `open`).

`RunSamples` is the data side: the run's samples (`server.services.reads.Reads`), ordered by t.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from server.reports.draw import esc, ltr_colors, polyline_segments, segment_colors
from server.services.reads import Reads
from webui.trail import TRAIL_CHUNK, TRAIL_STEP_M  # the live trail's spacing and node size

SPEEDS = {"0.25x": 0.25, "0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
COLUMNS = ("lap", "t", "x", "y", "psi", "theta", "theta_star", "lean_target", "v", "a_y", "ltr")
PLOT_WINDOW_S = 10.0
PLOT_EVERY_S = 0.1  # the plot and readout follow playback at 10 Hz at most
FINISHED = ("completed", "stopped", "failed", "aborted")
RUNS_LISTED = 200  # the newest runs looked at for the dropdown
ROLL_COLORS = {True: (31, 111, 180), False: (232, 120, 12)}  # roll ON #1f6fb4, roll OFF #e8780c
LIVE_NODES = ("/robot", "/trail", "/loads", "/mpc")  # the live view's nodes a replaying browser hides


class RunSamples:
    """One run's stored samples as float columns ordered by t (None -> NaN)."""

    def __init__(self, reads: Reads, run_id: int):
        raw = reads.get_samples(run_id, columns=COLUMNS)
        cols = {k: np.array([np.nan if v is None else v for v in raw[k]], float) for k in COLUMNS}
        ok = np.isfinite(cols["t"]) & np.isfinite(cols["x"]) & np.isfinite(cols["y"])
        order = np.argsort(cols["t"][ok], kind="stable")
        self.cols = {k: v[ok][order] for k, v in cols.items()}
        self.run_id = run_id
        self.t = self.cols["t"]
        if len(self.t) < 2:
            raise ValueError(f"run {run_id} has {len(self.t)} stored samples with a position: nothing to replay")
        self.t_start, self.t_end = float(self.t[0]), float(self.t[-1])
        v = np.nan_to_num(self.cols["v"])
        self.distance = np.concatenate([[0.0], np.cumsum(v[:-1] * np.diff(self.t))])  # wheels turn by it

    def __len__(self) -> int:
        return len(self.t)

    def index_at(self, t: float) -> int:
        """The last sample at or before t (the first one before the start)."""
        return int(np.clip(np.searchsorted(self.t, t + 1e-9, side="right") - 1, 0, len(self.t) - 1))

    def sample(self, i: int) -> dict:
        return {k: (None if not math.isfinite(v[i]) else float(v[i])) for k, v in self.cols.items()}

    def trail_points(self) -> np.ndarray:
        """Sample indices of the trail: one each TRAIL_STEP_M of travel."""
        x, y = self.cols["x"], self.cols["y"]
        keep, lx, ly = [0], x[0], y[0]
        for i in range(1, len(x)):
            if math.hypot(x[i] - lx, y[i] - ly) >= TRAIL_STEP_M:
                keep.append(i)
                lx, ly = x[i], y[i]
        return np.asarray(keep, int)


def heading_deg(psi_rad: float) -> float:
    """A heading [rad] in degrees wrapped to (-180, 180]: the stored psi is continuous (unwrapped),
    so after two left laps it reads 724.75 where a person reads 4.75 (issue 23)."""
    d = math.degrees(psi_rad)
    w = d - 360.0 * math.ceil((d - 180.0) / 360.0)
    return 180.0 if w <= -180.0 else w


def readout_html(s: dict | None, run: dict | None) -> str:
    """The sample at t; each value cell carries data-key / data-value (the stored number, radians
    for angles) beside the shown text (degrees; the heading wrapped to (-180, 180]), so a page
    and the data can be compared."""
    def cell(key, text, value):
        v = "" if value is None else repr(float(value))
        return f"<td data-key='{key}' data-value='{v}'><b>{text}</b></td>"

    def deg(key, wrap=False):
        v = None if s is None else s.get(key)
        return cell(key, "–" if v is None else f"{heading_deg(v) if wrap else math.degrees(v):+.2f}", v)

    def num(key, fmt):
        v = None if s is None else s.get(key)
        return cell(key, "–" if v is None else format(v, fmt), v)

    head = "no run loaded" if run is None else (
        f"run #{run['id']} · {esc(str(run.get('plant')))} · roll {'ON' if run.get('roll') else 'OFF'}")
    td = "style='padding:1px 6px 1px 0'"
    return (f"<div class='replay-readout' style='font-size:0.85em'><div>{head}</div><table style='width:100%'>"
            f"<tr><td {td}>t [s]</td>{num('t', '.2f')}<td {td}>lap</td>{num('lap', '.0f')}</tr>"
            f"<tr><td {td}>x [m]</td>{num('x', '.3f')}<td {td}>y [m]</td>{num('y', '.3f')}</tr>"
            f"<tr><td {td}>psi [deg]</td>{deg('psi', wrap=True)}<td {td}>v [m/s]</td>{num('v', '.2f')}</tr>"
            f"<tr><td {td}>roll θ [deg]</td>{deg('theta')}<td {td}>θ* [deg]</td>{deg('theta_star')}</tr>"
            f"<tr><td {td}>LTR</td>{num('ltr', '+.3f')}<td {td}>a_y [m/s²]</td>{num('a_y', '+.2f')}</tr>"
            "</table></div>")


def banner_md(run: dict) -> str:
    """What a replaying browser's "Track and run" box says first: the replayed run, not the live one."""
    laps = run.get("laps_completed")
    return (f"**replaying run #{run['id']}** · {esc(str(run.get('plant')))} · roll {'ON' if run.get('roll') else 'OFF'}"
            + (f" · {laps} laps" if laps is not None else "") + "  \n<small>the status below is the live view's</small>")


class ReplayPanel:
    """run_box: (the shared "Track and run" folder, an order at its top) where a replaying browser
    is told which run it replays; camera: this browser's webui.camera.CameraMode, which follows
    the replayed robot."""

    def __init__(self, reads: Reads, client, order: float | None = None, expand: bool = False,
                 run_box: tuple | None = None, camera=None):
        self.reads, self.client = reads, client
        self.run_box, self.camera = run_box, camera
        self.banner = None
        self._lock = threading.RLock()
        self.samples: RunSamples | None = None
        self.run: dict | None = None
        self.t = 0.0
        self.index = 0
        self.playing = False
        self._last_tick: float | None = None
        self._last_plot = 0.0
        self.robot = None
        self._tag = None
        self.hidden_live: list = []
        self._chunks: list = []
        self._head = None
        self._trail_idx = np.zeros(0, int)
        g = client.gui
        self.folder = g.add_folder("Replay a finished run", order=order, expand_by_default=expand)
        with self.folder:
            self.run_dd = g.add_dropdown("Run", ["(no finished run)"], initial_value="(no finished run)")
            self.load_btn = g.add_button("Replay this run")
            self.slider = g.add_slider("t [s]", min=0.0, max=1.0, step=0.02, initial_value=0.0, disabled=True)
            self.play_btn = g.add_button("Play", disabled=True)
            self.speed = g.add_dropdown("Speed", list(SPEEDS), initial_value="1x")
            self.readout = g.add_html(readout_html(None, None))
            self.plot = g.add_uplot(
                data=(np.zeros(2), np.zeros(2), np.zeros(2)),
                series=({"label": "t [s]"}, {"label": "theta [deg]", "stroke": "#1f77b4", "width": 2},
                        {"label": "theta* [deg]", "stroke": "#d62728", "width": 2, "dash": (6.0, 4.0)}),
                scales={"x": {"time": False}}, height=130, aspect=2.2)
            self.msg = g.add_markdown("_pick a run, or open /viser/?run=ID&t=SECONDS_")
            self.live_btn = g.add_button("Back to live", disabled=True)
        self.refresh_runs()

        @self.load_btn.on_click
        def _(_event) -> None:
            rid = self._dd_run()
            if rid is not None:
                self._guard(lambda: self.open(rid))

        @self.slider.on_update
        def _(event) -> None:
            if event.client is not None:  # the browser's scrub; our own writes come back with None
                self.seek(float(self.slider.value))

        @self.play_btn.on_click
        def _(_event) -> None:
            self.set_playing(not self.playing)

        @self.live_btn.on_click
        def _(_event) -> None:
            self.close()

    def _guard(self, action) -> None:
        try:
            action()
        except Exception as exc:  # noqa: BLE001 - NotFound, a run without samples: shown, one line
            self.msg.content = f"**{esc(str(exc))}**"

    # --- runs -----------------------------------------------------------------------------------

    def refresh_runs(self, rows: list[dict] | None = None) -> None:
        """The run dropdown from the newest runs (rows: as read once for every browser)."""
        rows = self.reads.list_runs(limit=RUNS_LISTED) if rows is None else rows
        rows = [r for r in rows if r.get("status") in FINISHED]
        opts = [f"#{r['id']} · {r.get('plant')} · roll {'ON' if r.get('roll') else 'OFF'}" for r in rows]
        opts = opts or ["(no finished run)"]
        if tuple(opts) != tuple(self.run_dd.options):
            value = self.run_dd.value
            self.run_dd.options = opts
            if value in opts:
                self.run_dd.value = value

    def _dd_run(self) -> int | None:
        v = self.run_dd.value
        return int(v.split()[0].lstrip("#")) if v.startswith("#") else None

    def open(self, run_id: int, t: float | None = None) -> None:
        """Load a finished run's samples and show it at t (its start by default)."""
        run = self.reads.get_run(run_id)
        if run is None:
            raise ValueError(f"no run {run_id}")
        if run.get("status") not in FINISHED:
            raise ValueError(f"run {run_id} is {run.get('status')}: the live view shows it as it drives")
        samples = RunSamples(self.reads, run_id)
        with self._lock:
            self.samples, self.run, self.playing = samples, run, False
            self._build_scene()
            label = next((o for o in self.run_dd.options if o.startswith(f"#{run_id} ")), None)
            if label is not None:
                self.run_dd.value = label
            self.slider.min, self.slider.max = samples.t_start, samples.t_end
            self.slider.disabled = self.play_btn.disabled = self.live_btn.disabled = False
            self.play_btn.label = "Play"
            self.msg.content = (f"{len(samples)} samples, t {samples.t_start:.2f}-{samples.t_end:.2f} s · "
                                f"link: `/viser/?run={run_id}&t=...`")
            self._show_banner()
            self.seek(samples.t_start if t is None else t, force_plot=True)

    def close(self) -> None:
        """Back to the live view: the replay's nodes go, the live ones show again."""
        with self._lock:
            self.playing, self.samples, self.run = False, None, None
            for h in self._chunks + ([self._head] if self._head is not None else []) + self.hidden_live:
                h.remove()
            self._chunks, self._head, self.hidden_live = [], None, []
            if self.robot is not None:
                self.client.scene.remove_by_name("/replay")
                self.robot = None
            self.slider.disabled = self.play_btn.disabled = self.live_btn.disabled = True
            self.readout.content = readout_html(None, None)
            self.msg.content = "_back to the live view_"
            if self.banner is not None:
                self.banner.remove()
                self.banner = None

    def _show_banner(self) -> None:
        """The replayed run named at the top of the shared "Track and run" box, for this browser
        only (a client element in the server's folder: the others keep the live status)."""
        if self.run_box is None:
            return
        text = banner_md(self.run)
        if self.banner is not None:
            self.banner.content = text
            return
        folder, order = self.run_box
        with folder:
            self.banner = self.client.gui.add_markdown(text, order=order)

    # --- the scene ------------------------------------------------------------------------------

    def _build_scene(self) -> None:
        from server.reports.robot_view import RobotView

        scene = self.client.scene
        if not self.hidden_live:  # client-scoped, invisible: they shadow the live nodes for this browser only
            self.hidden_live = [scene.add_frame(name, show_axes=False, visible=False) for name in LIVE_NODES]
        for h in self._chunks + ([self._head] if self._head is not None else []):
            h.remove()
        self._chunks, self._head = [], None
        if self.robot is None:
            self.robot = RobotView(scene, "/replay/robot")
        color = ROLL_COLORS[bool(self.run.get("roll"))]
        # the run's color on the trunk (a plate on its top), as in the reports' 3D replay
        self._tag = scene.add_box(f"{self.robot.trunk_name}/tag", color=color, dimensions=(0.24, 0.08, 0.02),
                                  position=(0.0, 0.0, 0.066))
        self._trail_idx = idx = self.samples.trail_points()
        for k, j in enumerate(range(0, max(len(idx) - 1, 0), TRAIL_CHUNK)):
            seg, col = self._trail_lines(idx[j:min(j + TRAIL_CHUNK, len(idx) - 1) + 1])
            self._chunks.append(scene.add_line_segments(f"/replay/trail/c{k}", seg, col, thickness=0.035,
                                                        visible=False))

    def _trail_lines(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(segments, colors) of the trail through samples idx, colored by |LTR|."""
        c = self.samples.cols
        seg = polyline_segments(c["x"][idx], c["y"][idx], 0.009, closed=False)
        return seg, segment_colors(ltr_colors(np.nan_to_num(np.abs(c["ltr"][idx]))), closed=False)

    def _draw_trail(self, i: int) -> None:
        """Full chunks before the trail point of sample i shown, the chunk holding it cut there."""
        n = int(np.searchsorted(self._trail_idx, i, side="right"))  # trail points up to sample i
        segs = max(n - 1, 0)
        full = segs // TRAIL_CHUNK
        for k, h in enumerate(self._chunks):
            h.visible = k < full
        if self._head is not None:
            self._head.remove()
            self._head = None
        rest = segs - full * TRAIL_CHUNK
        if rest > 0:
            seg, col = self._trail_lines(self._trail_idx[full * TRAIL_CHUNK: full * TRAIL_CHUNK + rest + 1])
            self._head = self.client.scene.add_line_segments("/replay/trail/head", seg, col, thickness=0.035)

    # --- time -----------------------------------------------------------------------------------

    def seek(self, t: float, force_plot: bool = False) -> None:
        """Show the run at t (clamped to the run): robot, trail, slider, readout, plot."""
        with self._lock:
            sm = self.samples
            if sm is None:
                return
            self.t = float(min(max(t, sm.t_start), sm.t_end))
            i = self.index = sm.index_at(self.t)
            s = sm.sample(i)
            wheel = float(sm.distance[i])
            with self.client.atomic():
                self.robot.pose(s["x"], s["y"], s["psi"] or 0.0, s["theta"] or 0.0,
                                (wheel / self.robot.geom.wheel_radius) % (2 * math.pi))
                if self.camera is not None:
                    self.camera.robot_at(s["x"], s["y"], s["psi"] or 0.0)
                self._draw_trail(i)
                self.slider.value = round(self.t, 2)
                now = time.monotonic()
                if force_plot or not self.playing or now - self._last_plot >= PLOT_EVERY_S:
                    self._last_plot = now
                    self.readout.content = readout_html(s, self.run)
                    self._draw_plot(i)

    def _draw_plot(self, i: int) -> None:
        sm = self.samples
        lo = int(np.searchsorted(sm.t, sm.t[i] - PLOT_WINDOW_S))
        sl = slice(lo, i + 1)
        step = max(1, (i + 1 - lo) // 300)
        t = sm.t[sl][::step]
        if len(t) < 2:
            t = np.array([sm.t[i], sm.t[i] + 1e-3])
            th = np.full(2, sm.cols["theta"][i])
            ts = np.full(2, sm.cols["theta_star"][i])
        else:
            th, ts = sm.cols["theta"][sl][::step], sm.cols["theta_star"][sl][::step]
        self.plot.data = (t.copy(), np.degrees(np.nan_to_num(th)), np.degrees(np.nan_to_num(ts)))

    def set_playing(self, playing: bool) -> None:
        with self._lock:
            if self.samples is None:
                return
            if playing and self.t >= self.samples.t_end:
                self.t = self.samples.t_start  # Play at the end starts over
            self.playing, self._last_tick = bool(playing), None
            self.play_btn.label = "Pause" if self.playing else "Play"
            if not self.playing:
                self.seek(self.t, force_plot=True)

    def tick(self, now: float) -> None:
        """Advance a playing replay by the wall time since the last tick times the speed."""
        with self._lock:
            if not self.playing or self.samples is None:
                self._last_tick = None
                return
            if self._last_tick is not None:
                t = self.t + (now - self._last_tick) * SPEEDS.get(self.speed.value, 1.0)
                if t >= self.samples.t_end:
                    self.seek(self.samples.t_end)
                    self.set_playing(False)
                else:
                    self.seek(t)
            self._last_tick = now
