"""The track editor's geometry, apart from any viser server: where a click ray meets the ground,
the validity check of a control-point track with its problem spots (crossings, folding or
too narrow boundaries), and control points for a stored or imported track.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from controller.track.geometry import TrackError, track_from_dict, track_from_points
from controller.track.check import first_crossing, validate_track
from controller.track.files import check_track_dict

CONVERT_SPACING_M = 0.5  # a segments track is edited as control points this far apart


class EditorError(Exception):
    """A track editor action that cannot be done (the message says why)."""


def slug(name: str) -> str:
    """A file name for a track name."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "track"


def ground_point(origin, direction, z: float = 0.0) -> tuple[float, float] | None:
    """Where the ray origin + t direction (t > 0) meets the plane z; None if it does not."""
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    if abs(d[2]) < 1e-9:
        return None
    t = (z - o[2]) / d[2]
    if not (t > 0 and math.isfinite(t)):
        return None
    p = o + t * d
    return float(p[0]), float(p[1])


def _intersection(a1, b1, a2, b2) -> tuple[float, float]:
    """Intersection of segments a1-b1 and a2-b2 (known to cross); their midpoint if parallel."""
    a1, b1, a2, b2 = (np.asarray(p, float) for p in (a1, b1, a2, b2))
    r, s = b1 - a1, b2 - a2
    den = r[0] * s[1] - r[1] * s[0]
    if abs(den) < 1e-15:
        m = 0.25 * (a1 + b1 + a2 + b2)
        return float(m[0]), float(m[1])
    t = ((a2[0] - a1[0]) * s[1] - (a2[1] - a1[1]) * s[0]) / den
    p = a1 + t * r
    return float(p[0]), float(p[1])


@dataclass
class Analysis:
    """The current track's validity and the spots to highlight."""

    ok: bool
    message: str
    track: object | None = None
    bad_left: np.ndarray | None = None  # per track sample: the left boundary folds or is too narrow
    bad_right: np.ndarray | None = None
    crossings: list[tuple[float, float]] = field(default_factory=list)  # (x, y) where lines cross


def analyze(points, width_m: float, robot_width_m: float, name: str = "track") -> Analysis:
    """Build the track from the control points and check it as the server does."""
    try:
        trk = track_from_points(points, width_m, name=name)
    except TrackError as exc:
        return Analysis(False, str(exc))
    try:
        validate_track(trk, robot_width_m)
        ok, message = True, f"valid: {trk.length_m:.2f} m, {len(points)} points, width {width_m:.2f} m"
    except TrackError as exc:
        ok, message = False, str(exc)
    narrow = (trk.w_left + trk.w_right) < robot_width_m
    bad_left = narrow | (trk.kappa * trk.w_left >= 1.0)
    bad_right = narrow | (-trk.kappa * trk.w_right >= 1.0)
    crossings = []
    center = np.column_stack([trk.x, trk.y])
    hit = first_crossing([center])
    if hit is not None:
        (_, i), (_, j) = hit
        m = len(center)
        crossings.append(_intersection(center[i], center[(i + 1) % m], center[j], center[(j + 1) % m]))
    left, right = trk.boundaries()
    hit = first_crossing([left, right])
    if hit is not None:
        (a, i), (b, j) = hit
        pa, pb = (left, right)[a], (left, right)[b]
        crossings.append(_intersection(pa[i], pa[(i + 1) % len(pa)], pb[j], pb[(j + 1) % len(pb)]))
    return Analysis(ok, message, trk, bad_left, bad_right, crossings)


def points_from_track_data(data: dict, name: str = "track") -> tuple[list[list[float]], float, str | None]:
    """(points, width_m, note) to edit a stored/imported track: points as they are; a
    segments track sampled along its centerline every ~0.5 m; per-point widths averaged."""
    d = check_track_dict(data)
    note = None
    if "points" in d and "width_m" in d:
        return [list(map(float, p)) for p in d["points"]], float(d["width_m"]), None
    trk = track_from_dict(d, name=name)
    width = float(np.mean(trk.w_left + trk.w_right))
    if "points" in d:
        note = f"per-point widths replaced by their mean, {width:.2f} m"
        return [list(map(float, p)) for p in d["points"]], width, note
    n = int(min(400, max(8, round(trk.length_m / CONVERT_SPACING_M))))
    s = np.arange(n) * trk.length_m / n
    x, y, _, _ = trk.interp(s)
    note = f"converted from {len(d['segments'])} segments to {n} control points"
    return [[round(float(a), 4), round(float(b), 4)] for a, b in zip(x, y)], width, note


# The raceline's speed colors span at least this much: a nearly constant speed (2.97-3.00 m/s)
# would otherwise stretch the whole ramp over 3 cm/s and read as one color per step of noise.
SPEED_MIN_SPAN = 1.0  # m/s


def speed_range(v, min_span: float = SPEED_MIN_SPAN) -> tuple[float, float]:
    """(lo, hi) of the speed color scale: the speeds' range, widened about its middle to min_span."""
    v = np.asarray(v, float)
    v = v[np.isfinite(v)]
    if not len(v):
        return 0.0, min_span
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < min_span:
        lo = max(0.0, 0.5 * (lo + hi) - 0.5 * min_span)
        hi = lo + min_span
    return lo, hi


def insertion_index(points, x: float, y: float) -> int:
    """Where a new point goes in the closed loop: into the segment it lengthens least (the
    nearest segment; a tie between two segments sharing the nearest vertex goes to the one the
    point lies along). Fewer than 3 points: appended."""
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) < 3:
        return len(p)
    a, b = p, np.roll(p, -1, axis=0)
    q = np.array([x, y], float)
    added = np.hypot(*(q - a).T) + np.hypot(*(q - b).T) - np.hypot(*(b - a).T)
    return int(np.argmin(added)) + 1
