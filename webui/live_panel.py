"""The live view's shared panel (Viser GUI): track and run dropdowns, the followed run's status,
roll theta vs theta*, the telemetry plots and the legends.

`LivePanel(gui, v_max, on_track, on_follow)` builds it in `gui` (the server's, so every browser
sees the same); its handles are public attributes, read by tests and written only here and by
`webui.scene.LiveScene`. `on_track(track_id)` and `on_follow(run_id | None)` are called when a
browser picks another track or run. The per-browser folders (run control, replay) sit between
(`control_folder`).
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from server.reports.draw import LTR_STOPS, RACELINE_STOPS, legend_html
from webui.live_layers import layers_legend_html
from webui.live_model import SAMPLE_COLUMNS

AUTO = "newest running run"
PLOT_SERIES = {  # key -> (title, column of SAMPLE_COLUMNS, y range or None)
    "ltr": ("LTR", "ltr", (-1.0, 1.0)),
    "a_y": ("a_y [m/s^2]", "a_y", None),
    "v": ("v [m/s]", "v", None),
    "solve_ms": ("MPC solve time [ms]", "solve_ms", None),
}
NO_TRACKS = "(no tracks)"


def track_label(row: dict) -> str:
    return f"{row['name']} (#{row['id']})"


def readout_html(s: dict | None) -> str:
    """The latest sample: roll and its target in degrees, LTR, v, a_y, t, the solve and the loop's timing."""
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


class LivePanel:
    def __init__(self, gui, v_max: float, on_track: Callable[[int], None],
                 on_follow: Callable[[int | None], None]):
        self.track_labels: dict[str, int] = {}
        self._quiet = False  # our own writes to the track dropdown are not a browser's pick
        gui.configure_theme(control_width="large", dark_mode=False, show_logo=False, show_share_button=False)
        # the page is /viser/: ../ is the dashboard
        gui.add_markdown("**rollrace live view** · [← dashboard](../) · [track editor](editor/)")
        # Per-browser elements join this box (client elements in a server folder): a replaying
        # browser's banner at its top (`box_top`), each browser's camera mode after the status.
        with gui.add_folder("Track and run") as self.track_folder:
            self.track_dd = gui.add_dropdown("Track", [NO_TRACKS], initial_value=NO_TRACKS)
            self.run_dd = gui.add_dropdown("Follow", [AUTO], initial_value=AUTO)
            self.status = gui.add_markdown("_no run yet_")
        self.box_top = self.track_dd.order - 0.5
        self.box_end = self.status.order + 0.5
        self.control_folder = gui.add_folder("Control")
        with gui.add_folder("Roll theta vs theta*"):
            self.readout = gui.add_html(readout_html(None))
            self.roll_plot = gui.add_uplot(
                data=(np.zeros(2), np.zeros(2), np.zeros(2)),
                series=({"label": "t [s]"}, {"label": "theta [deg]", "stroke": "#1f77b4", "width": 2},
                        {"label": "theta* [deg]", "stroke": "#d62728", "width": 2, "dash": (6.0, 4.0)}),
                scales={"x": {"time": False}}, height=150, aspect=2.0)
        self.plots = {}
        with gui.add_folder("Telemetry"):
            for key, (title, _, yrange) in PLOT_SERIES.items():
                scales: dict[str, Any] = {"x": {"time": False}}
                if yrange is not None:
                    scales["y"] = {"auto": False, "range": yrange}
                self.plots[key] = gui.add_uplot(
                    data=(np.zeros(2), np.zeros(2)),
                    series=({"label": "t [s]"}, {"label": title, "stroke": "#2b6cb0", "width": 1.5}),
                    title=title, scales=scales, height=120, aspect=2.5)
        with gui.add_folder("Legend"):
            self.layers_legend = gui.add_html(layers_legend_html())  # which line is which
            self.speed_legend = gui.add_html(legend_html("raceline speed", RACELINE_STOPS, 0.0, v_max, "m/s"))
            gui.add_html(legend_html("trail |LTR| (1: wheel lift-off)", LTR_STOPS, 0.0, 1.0))
            self.notes = gui.add_markdown("")

        @self.track_dd.on_update
        def _(_event) -> None:
            if not self._quiet and self.track_dd.value in self.track_labels:
                on_track(self.track_labels[self.track_dd.value])

        @self.run_dd.on_update
        def _(_event) -> None:
            value = self.run_dd.value
            on_follow(None if value == AUTO else int(value.split()[0].lstrip("#")))

    # --- dropdowns -------------------------------------------------------------------------------

    def set_tracks(self, rows: list[dict], shown: int | None) -> int | None:
        """The track dropdown from the stored tracks, the shown one selected (the first when it
        is gone); the id selected, or None when the list did not change."""
        labels = {track_label(r): r["id"] for r in rows}
        if not labels or list(labels) == list(self.track_labels):
            return None
        self.track_labels = labels
        current = next((lbl for lbl, tid in labels.items() if tid == shown), next(iter(labels)))
        self._write_track(list(labels), current)
        return labels[current]

    def select_track(self, row: dict) -> None:
        label = track_label(row)
        if label in self.track_labels and self.track_dd.value != label:
            self._write_track(None, label)

    def _write_track(self, options: list[str] | None, value: str) -> None:
        self._quiet = True
        try:
            if options is not None:
                self.track_dd.options = options
            self.track_dd.value = value
        finally:
            self._quiet = False

    def set_runs(self, active: list[int], follow: int | None) -> None:
        """The run dropdown: the newest running run, the running ones, and the followed one."""
        options = [AUTO] + [f"#{r}" for r in sorted(active, reverse=True)]
        if follow is not None and f"#{follow}" not in options:
            options.append(f"#{follow}")
        if tuple(options) != tuple(self.run_dd.options):
            value = self.run_dd.value
            self.run_dd.options = options
            if value in options:
                self.run_dd.value = value

    # --- what the followed run shows -------------------------------------------------------------

    def show_text(self, status: str, notes: str) -> None:
        if self.status.content != status:
            self.status.content = status
        if self.notes.content != notes:
            self.notes.content = notes

    def show_plots(self, data: np.ndarray, latest: dict | None) -> None:
        """Rows of SAMPLE_COLUMNS into the plots, the latest sample into the readout."""
        col = {k: SAMPLE_COLUMNS.index(k) for k in SAMPLE_COLUMNS}
        t = data[:, col["t"]].copy()
        for key, handle in self.plots.items():
            handle.data = (t, data[:, col[PLOT_SERIES[key][1]]].copy())
        self.roll_plot.data = (t, np.degrees(data[:, col["theta"]]), np.degrees(data[:, col["theta_star"]]))
        self.readout.content = readout_html(latest)
