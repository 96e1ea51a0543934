"""The track editor's drawing into one scene (a client's): control polygon, track with its
problem spots, raceline by speed. Pure functions of the state they are given."""

from __future__ import annotations

import numpy as np

from server.reports.draw import (
    CENTER_RGB,
    SPEED_STOPS,
    TRACK_RGB,
    dashed,
    decimate,
    legend_html,
    polyline_segments,
    segment_colors,
    speed_colors,
    track_lines,
)
from webui.track_design import speed_range

POINT_RGB = (40, 110, 230)
FIRST_RGB = (30, 170, 70)
SELECTED_RGB = (250, 140, 20)
PROBLEM_RGB = (230, 30, 40)
POLYGON_RGB = (160, 170, 200)
POINT_RADIUS = 0.1


def point_color(k: int, selected: int | None) -> tuple[int, int, int]:
    return SELECTED_RGB if k == selected else FIRST_RGB if k == 0 else POINT_RGB


def draw_polygon(scene, points) -> None:
    if len(points) >= 2:
        p = np.asarray(points, float)
        scene.add_line_segments("/editor/polygon", polyline_segments(p[:, 0], p[:, 1], 0.002), POLYGON_RGB,
                                thickness=0.01)
    else:
        scene.remove_by_name("/editor/polygon")


def draw_track(scene, a) -> None:
    """The centerline and boundaries of Analysis `a`, folding/narrow stretches and crossings red."""
    trk = a.track
    if trk is None:
        for n in ("center", "left", "right", "problems"):
            scene.remove_by_name(f"/editor/{n}")
        return
    idx = decimate(len(trk.s), int(round(0.05 / trk.ds)))
    lines = track_lines(trk)
    scene.add_line_segments("/editor/center", dashed(lines["center"]), CENTER_RGB, thickness=0.015)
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


def raceline_legend(v, lap: float, stops=SPEED_STOPS) -> tuple[str, float, float]:
    """(legend HTML, lo, hi) of a raceline's speed colors (webui.track_design.speed_range);
    the live view's raceline legend too (its own color stops: blues, apart from its trail)."""
    v = np.asarray(v, float)
    lo, hi = speed_range(v)
    title = f"raceline speed {np.nanmin(v):.2f}-{np.nanmax(v):.2f} m/s, scale {lo:.2f}-{hi:.2f} (lap {lap:.2f} s)"
    return legend_html(title, stops, lo, hi), lo, hi


def draw_raceline(scene, d: dict) -> tuple[int, str]:
    """The raceline colored by speed; (its number of points, its legend)."""
    x, y, v = (np.asarray(d[k], float) for k in ("x", "y", "v"))
    legend, lo, hi = raceline_legend(v, d.get("lap_time_s", float("nan")))
    scene.add_line_segments("/editor/raceline", polyline_segments(x, y, 0.006),
                            segment_colors(speed_colors(v, lo, hi)), thickness=0.04)
    return len(x), legend
