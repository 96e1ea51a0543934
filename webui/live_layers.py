"""What the live view draws into its Viser scene besides the robot and the trail: the track, its
raceline colored by speed, the per-wheel load arrows and the MPC's predicted horizon.

Each takes the scene (`server.scene`) and what to draw; the owner (webui.scene.LiveScene) calls
them under its lock, inside `server.atomic()` where several nodes change together.
"""

from __future__ import annotations

import math

import numpy as np

from server.reports.draw import (CENTER_RGB, HORIZON_RGB, LTR_STOPS, RACELINE_STOPS, START_RGB, TRACK_RGB, colormap,
                                 dashed, esc, ltr_colors, polyline_segments, segment_colors, track_lines)
from webui.editor_draw import raceline_legend

WHEELS = ("fr", "fl", "rr", "rl")


def _swatch(rgb, dash: bool = False) -> str:
    fill = (f"repeating-linear-gradient(to right, rgb{tuple(rgb)} 0 6px, transparent 6px 10px)" if dash
            else f"rgb{tuple(rgb)}")
    return f"<span style='display:inline-block;width:26px;height:5px;margin-right:6px;background:{fill}'></span>"


def _ramp(stops) -> str:
    grad = ", ".join(f"rgb{c} {100 * p:.0f}%" for p, c in stops)
    return (f"<span style='display:inline-block;width:26px;height:5px;margin-right:6px;"
            f"background:linear-gradient(to right, {grad})'></span>")


def layers_legend_html() -> str:
    """Which line is which in the scene (the colors of draw_track, draw_raceline, the trail and
    the horizon), for the panel's legend."""
    rows = [(_swatch(TRACK_RGB), "track edges"), (_swatch(CENTER_RGB, dash=True), "centre line"),
            (_swatch(START_RGB), "start line"), (_ramp(RACELINE_STOPS), "raceline, by speed (light: slow, navy: fast)"),
            (_ramp(LTR_STOPS), "trail, by |LTR| (green: level, red: lift-off)"),
            (_swatch(HORIZON_RGB), "MPC predicted horizon")]
    return ("<div class='scene-legend' style='font-size:0.8em;line-height:1.6'>"
            + "".join(f"<div>{sw}{esc(text)}</div>" for sw, text in rows) + "</div>")


def draw_track(scene, grid, trk) -> None:
    """Centerline (dashed), both boundaries and the start line; the ground grid around the track."""
    lines = track_lines(trk)
    scene.add_line_segments("/track/center", dashed(lines["center"]), CENTER_RGB, thickness=0.02)
    scene.add_line_segments("/track/left", lines["left"], TRACK_RGB, thickness=0.04)
    scene.add_line_segments("/track/right", lines["right"], TRACK_RGB, thickness=0.04)
    left, right = trk.boundaries()
    start = np.array([[[left[0, 0], left[0, 1], 0.005], [right[0, 0], right[0, 1], 0.005]]], np.float32)
    scene.add_line_segments("/track/start", start, START_RGB, thickness=0.06)
    lo = np.min(np.vstack(trk.boundaries()), axis=0)
    hi = np.max(np.vstack(trk.boundaries()), axis=0)
    grid.width = grid.height = math.ceil(float(np.max(hi - lo)) + 4.0)
    grid.position = (float(0.5 * (lo[0] + hi[0])), float(0.5 * (lo[1] + hi[1])), -0.002)


def draw_raceline(scene, row: dict | None) -> str | None:
    """A stored raceline colored by speed (the legend's HTML), or none drawn (None) when `row`
    is None: the caller passes only a raceline that fits the shown track."""
    if row is None:
        scene.remove_by_name("/track/raceline")
        return None
    d = row["data"]
    x, y, v = (np.asarray(d[k], float) for k in ("x", "y", "v"))
    # the editor's legend: a scale never stretched over a few cm/s (webui.track_design.speed_range)
    legend, v_lo, v_hi = raceline_legend(v, row.get("lap_time_s") or float("nan"), RACELINE_STOPS)
    # under the trail (z 0.008) and wider, so the trail reads on top of it
    scene.add_line_segments("/track/raceline", polyline_segments(x, y, 0.006),
                            segment_colors(raceline_colors(v, v_lo, v_hi)), thickness=0.06)
    return legend


def raceline_colors(v, v_lo: float, v_hi: float) -> np.ndarray:
    """The live view's raceline colors by speed (RACELINE_STOPS: blues, apart from the trail's)."""
    return colormap(v, v_lo, v_hi, RACELINE_STOPS)


class LoadArrows:
    """Four arrows at the tires, length load / (m g / 4), red as a wheel unloads; hidden for a
    sample without loads (the bicycle)."""

    def __init__(self, scene, robot, g: float):
        self.scene, self.robot, self.g = scene, robot, g
        self.handle = None

    def draw(self, s: dict) -> None:
        loads = [s.get(f"load_{w}") for w in WHEELS]
        if any(v is None for v in loads):
            if self.handle is not None:
                self.handle.visible = False
            return
        share = np.asarray(loads, float) / (self.robot.mass_kg * self.g / 4.0)
        psi = float(s.get("psi") or 0.0)
        out = np.array([-math.sin(psi), math.cos(psi), 0.0])
        side = np.array([-1.0, 1.0, -1.0, 1.0])[:, None]  # FR, FL, RR, RL: left positive
        base = self.robot.wheel_contacts + 0.09 * side * out + np.array([0.0, 0.0, 0.01])
        tip = base + np.column_stack([np.zeros(4), np.zeros(4), 0.3 * np.clip(share, 0.0, 3.0)])
        pts = np.stack([base, tip], axis=1).astype(np.float32)
        colors = ltr_colors(np.clip(1.0 - share, 0.0, 1.0))  # 1 - load share: red when a wheel unloads
        if self.handle is None:
            self.handle = self.scene.add_arrows("/loads", pts, colors, shaft_radius=0.012, head_radius=0.03,
                                                head_length=0.05)
        else:
            self.handle.points = pts
            self.handle.colors = colors
            self.handle.visible = True


class Horizon:
    """The MPC's predicted (x, y) as a magenta line; removed when there is none."""

    def __init__(self, scene):
        self.scene = scene
        self.handle = None

    def draw(self, p: np.ndarray | None) -> None:
        if p is None or len(p) < 2:
            self.scene.remove_by_name("/mpc/horizon")
            self.handle = None
            return
        seg = polyline_segments(p[:, 0], p[:, 1], 0.05, closed=False)
        if self.handle is None:
            self.handle = self.scene.add_line_segments("/mpc/horizon", seg, HORIZON_RGB, thickness=0.03)
        else:
            self.handle.points = seg
            self.handle.colors = np.broadcast_to(np.asarray(HORIZON_RGB, np.uint8), seg.shape).copy()
