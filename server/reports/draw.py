"""Drawing helpers shared by the 3D views (live scene, track editor, report replay): color
ramps and legends, line segments of polylines and tracks, a camera that frames a track.
Pure functions of their arguments; nothing here touches a viser server.
"""

from __future__ import annotations

import html

import numpy as np


def esc(text) -> str:
    """Text for a GUI markdown/HTML element (quotes kept: Markdown shows entities literally)."""
    return html.escape(str(text), quote=False)

# A perceptual blue -> cyan -> green -> yellow -> red ramp ("turbo"-like) for speed.
SPEED_STOPS = ((0.0, (48, 18, 59)), (0.15, (70, 107, 227)), (0.35, (40, 188, 235)), (0.5, (50, 241, 152)),
               (0.65, (164, 252, 60)), (0.8, (251, 185, 56)), (0.92, (230, 86, 20)), (1.0, (122, 4, 3)))
# |LTR|: green (level) -> yellow -> red at 1 (wheel lift-off).
LTR_STOPS = ((0.0, (40, 170, 80)), (0.5, (240, 210, 40)), (0.8, (240, 110, 30)), (1.0, (200, 20, 30)))
# The 3D views' layers, told apart on viser's light ground (issue 23: pale edges, centre line,
# raceline and trail looked alike): the track in neutral darks (edges solid, the centre line
# dashed, the start line black), the raceline in blues only (RACELINE_STOPS), the trail in the
# |LTR| greens to reds (LTR_STOPS), the MPC horizon magenta: no two layers share a hue.
TRACK_RGB = (55, 58, 66)
CENTER_RGB = (135, 138, 148)
START_RGB = (0, 0, 0)
HORIZON_RGB = (220, 60, 220)
# Raceline speed in the live view, slow -> fast: light cyan -> blue -> navy (no green, yellow or red:
# those are the trail's |LTR|).
RACELINE_STOPS = ((0.0, (0, 190, 235)), (0.5, (35, 100, 225)), (1.0, (25, 25, 120)))


def colormap(values, lo: float, hi: float, stops=SPEED_STOPS) -> np.ndarray:
    """RGB uint8 (N, 3) of `values` mapped linearly from [lo, hi] onto the color stops."""
    v = np.asarray(values, dtype=float)
    span = hi - lo if hi > lo else 1.0
    u = np.clip((np.nan_to_num(v, nan=lo) - lo) / span, 0.0, 1.0)
    pos = np.array([p for p, _ in stops])
    rgb = np.array([c for _, c in stops], dtype=float)
    out = np.column_stack([np.interp(u, pos, rgb[:, k]) for k in range(3)])
    return np.round(out).astype(np.uint8).reshape(v.shape + (3,))


def speed_colors(v, v_min: float, v_max: float) -> np.ndarray:
    return colormap(v, v_min, v_max, SPEED_STOPS)


def ltr_colors(ltr) -> np.ndarray:
    """|LTR| in [0, 1] (1: a wheel lifts off) to green -> red."""
    return colormap(np.abs(np.asarray(ltr, dtype=float)), 0.0, 1.0, LTR_STOPS)


def polyline_segments(x, y, z: float = 0.0, closed: bool = True) -> np.ndarray:
    """(N, 2, 3) line segments joining consecutive points (and the last to the first if closed)."""
    p = np.column_stack([np.asarray(x, float), np.asarray(y, float), np.full(len(x), float(z))])
    q = np.roll(p, -1, axis=0) if closed else p[1:]
    p = p if closed else p[:-1]
    return np.stack([p, q], axis=1).astype(np.float32)


def dashed(segments: np.ndarray, on: int = 2, off: int = 2) -> np.ndarray:
    """Every other run of `on` segments of (N, 2, 3) line segments, `off` left out between: a
    dashed line (Viser's line segments have no dash pattern of their own)."""
    keep = (np.arange(len(segments)) % (on + off)) < on
    return segments[keep]


def segment_colors(rgb: np.ndarray, closed: bool = True) -> np.ndarray:
    """(N, 2, 3) per-vertex colors for `polyline_segments` from per-point colors (N, 3)."""
    rgb = np.asarray(rgb, dtype=np.uint8)
    nxt = np.roll(rgb, -1, axis=0) if closed else rgb[1:]
    cur = rgb if closed else rgb[:-1]
    return np.stack([cur, nxt], axis=1)


def decimate(n: int, step: int) -> np.ndarray:
    """Indices 0, step, 2 step, ... < n (at least 8 of them when n allows)."""
    step = max(1, min(int(step), max(1, n // 8)))
    return np.arange(0, n, step)


def legend_html(title: str, stops, lo: float, hi: float, unit: str = "", ticks: int = 5) -> str:
    """A horizontal color bar with tick labels, for the GUI panel."""
    grad = ", ".join(f"rgb{c} {100 * p:.0f}%" for p, c in stops)
    labels = "".join(
        f"<span>{lo + (hi - lo) * k / (ticks - 1):.2f}</span>" for k in range(ticks))
    return (f"<div style='font-size:0.8em;margin:2px 0 6px 0'>"
            f"<div style='margin-bottom:2px'>{esc(title)}{(' [' + esc(unit) + ']') if unit else ''}</div>"
            f"<div style='height:12px;border-radius:3px;background:linear-gradient(to right, {grad})'></div>"
            f"<div style='display:flex;justify-content:space-between;opacity:0.8'>{labels}</div></div>")


def track_lines(track, step_m: float = 0.05) -> dict[str, np.ndarray]:
    """Decimated centerline and boundaries of a `Track` as (N, 2, 3) segments."""
    idx = decimate(len(track.s), int(round(step_m / track.ds)))
    left, right = track.boundaries()
    return {
        "center": polyline_segments(track.x[idx], track.y[idx], 0.003),
        "left": polyline_segments(left[idx, 0], left[idx, 1], 0.004),
        "right": polyline_segments(right[idx, 0], right[idx, 1], 0.004),
    }


def track_view(track) -> tuple[np.ndarray, np.ndarray]:
    """(camera position, look-at) that frames the whole track from above at an angle."""
    left, right = track.boundaries()
    pts = np.vstack([left, right])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    c = 0.5 * (lo + hi)
    ext = max(float(np.max(hi - lo)), 1.0)
    # looking at a point right of the center, so the track sits left of the GUI panel
    look = np.array([c[0] + 0.2 * ext, c[1], 0.0])
    return look + np.array([-0.1 * ext, -0.9 * ext, 0.8 * ext]), look
