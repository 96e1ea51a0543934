"""Whether the robot can race a track: finite samples, positive widths, room for the robot, no
self-crossing centerline, no folding or crossing boundaries. The first problem found is raised
as a TrackError that names the place (s) where it is.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.params import VehicleParams
from controller.track.geometry import Track, TrackError, load_track, track_from_dict


def validate_track(track: Track, robot_width_m: float | None = None) -> None:
    """Raise TrackError if the robot cannot race this track; the first problem found wins."""
    if robot_width_m is None:
        robot_width_m = VehicleParams().robot_width_m
    for field in ("s", "x", "y", "psi", "kappa", "w_left", "w_right"):
        if not np.all(np.isfinite(getattr(track, field))):
            raise TrackError(f"track '{track.name}': {field} contains NaN or infinite values")
    if len(track.s) < 8:
        raise TrackError(f"track '{track.name}': only {len(track.s)} samples, at least 8 needed")
    for side, w in (("left", track.w_left), ("right", track.w_right)):
        if np.any(w <= 0):
            i = int(np.argmin(w))
            raise TrackError(f"track '{track.name}': {side} width is {w[i]:.3f} m at s = {track.s[i]:.2f} m; widths must be positive")
    total = track.w_left + track.w_right
    if total.min() < robot_width_m:
        i = int(np.argmin(total))
        raise TrackError(f"track '{track.name}' is too narrow: {total[i]:.3f} m at s = {track.s[i]:.2f} m, "
                         f"the robot is {robot_width_m:.3f} m wide")
    pts = np.column_stack([track.x, track.y])
    hit = first_crossing([pts])
    if hit is not None:
        (_, i), (_, j) = hit
        raise TrackError(f"track '{track.name}': the centerline crosses itself at s = {track.s[i]:.2f} m "
                         f"and s = {track.s[j]:.2f} m")
    # An offset curve folds (cusps) where the half-width exceeds the radius on that side.
    for side, fold in (("left", track.kappa * track.w_left), ("right", -track.kappa * track.w_right)):
        if np.any(fold >= 1.0):
            i = int(np.argmax(fold >= 1.0))
            raise TrackError(f"track '{track.name}': the {side} boundary folds at s = {track.s[i]:.2f} m "
                             f"(radius {1 / abs(track.kappa[i]):.3f} m is smaller than the {side} half-width "
                             f"{fold[i] / abs(track.kappa[i]):.3f} m)")
    hit = first_crossing(list(track.boundaries()))
    if hit is not None:
        (a, i), (b, j) = hit
        sides = ("left", "right")
        what = f"{sides[a]} boundary crosses itself" if a == b else "left and right boundaries cross"
        raise TrackError(f"track '{track.name}': the {what} near s = {track.s[i]:.2f} m and s = {track.s[j]:.2f} m")


def first_crossing(polys: list[np.ndarray]):
    """First pair of crossing chords among closed polylines, as ((poly, i), (poly, j)), or None.

    Chords are bucketed on a grid whose cell is as large as the longest chord, so each chord
    touches at most 2x2 cells and only chords sharing a cell are tested: O(M), not O(M^2).
    """
    a = np.vstack(polys)
    b = np.vstack([np.roll(p, -1, axis=0) for p in polys])
    poly = np.concatenate([np.full(len(p), k) for k, p in enumerate(polys)])
    idx = np.concatenate([np.arange(len(p)) for p in polys])
    size = np.array([len(p) for p in polys])[poly]
    cell = max(float(np.max(np.abs(b - a))), 1e-12) * 1.0001
    lo = np.floor(np.minimum(a, b) / cell).astype(np.int64)
    hi = np.floor(np.maximum(a, b) / cell).astype(np.int64)
    lo0 = lo.min(axis=0)
    ncol = int(hi[:, 1].max() - lo0[1]) + 2
    keys, chords = [], []
    for ox, oy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        ok = (lo[:, 0] + ox <= hi[:, 0]) & (lo[:, 1] + oy <= hi[:, 1])
        keys.append((lo[ok, 0] + ox - lo0[0]) * ncol + (lo[ok, 1] + oy - lo0[1]))
        chords.append(np.nonzero(ok)[0])
    keys, chords = np.concatenate(keys), np.concatenate(chords)
    order = np.argsort(keys, kind="stable")
    keys, chords = keys[order], chords[order]
    pi, pj = [], []
    for off in range(1, len(keys)):
        same = keys[off:] == keys[:-off]
        if not same.any():
            break
        pi.append(chords[:-off][same])
        pj.append(chords[off:][same])
    if not pi:
        return None
    i, j = np.concatenate(pi), np.concatenate(pj)
    i, j = np.minimum(i, j), np.maximum(i, j)
    # Neighbouring chords of one polyline share an endpoint; that is not a crossing.
    gap = np.abs(idx[i] - idx[j])
    adjacent = (poly[i] == poly[j]) & ((gap <= 1) | (gap == size[i] - 1))
    i, j = i[~adjacent], j[~adjacent]

    def orient(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[:, 1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[:, 0] - p[:, 0])

    a1, b1, a2, b2 = a[i], b[i], a[j], b[j]
    cross = (orient(a1, b1, a2) * orient(a1, b1, b2) <= 0) & (orient(a2, b2, a1) * orient(a2, b2, b1) <= 0)
    # Bounding boxes must overlap too, or collinear chords far apart would count.
    cross &= np.all(np.minimum(a1, b1) <= np.maximum(a2, b2), axis=1)
    cross &= np.all(np.minimum(a2, b2) <= np.maximum(a1, b1), axis=1)
    if not cross.any():
        return None
    k = np.nonzero(cross)[0]
    k = k[np.argmin(np.minimum(i[k], j[k]))]
    return (int(poly[i[k]]), int(idx[i[k]])), (int(poly[j[k]]), int(idx[j[k]]))


def raceable_track(data: dict, name: str | None = None, robot_width_m: float | None = None) -> Track:
    """The Track of a description (segments or points) if the robot can race it, else TrackError:
    the one gate every entry uses (API, store, CLI), so a track is accepted by all or by none."""
    track = track_from_dict(data, name=name)
    validate_track(track, robot_width_m)
    return track


def load_raceable_track(path: str | Path, robot_width_m: float | None = None) -> Track:
    """`raceable_track` of a track file (JSON or TUMFTM CSV)."""
    track = load_track(path)
    validate_track(track, robot_width_m)
    return track
