"""Closed race tracks: centerline geometry vs arc length, Frenet projection, validity.

A track comes from constant-curvature segments (the paper's L-track format), from control
points (periodic spline) or from a TUMFTM CSV (`controller.track.files`). Every source ends up
as the same `Track`: uniformly sampled arrays over s in [0, L), periodic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial import cKDTree

from controller.track.files import (
    MAX_ABS_M,
    MAX_INPUT_POINTS,
    TrackError,
    check_track_dict,
    read_track_csv,
    read_track_json,
    write_track_csv,
)

__all__ = [
    "Track", "TrackError", "track_from_segments", "track_from_points", "track_from_dict",
    "load_track", "load_track_csv", "save_track_csv",
]

MAX_SAMPLES = 1_000_000
CLOSE_POS_M = 0.01
CLOSE_PSI_RAD = 1e-3


def _scalar_or_array(a: np.ndarray, like) -> np.ndarray | float:
    return float(a) if np.ndim(like) == 0 else a


@dataclass(frozen=True, eq=False)  # eq=False: arrays have no truth value, compare by identity
class Track:
    name: str
    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    psi: np.ndarray
    kappa: np.ndarray
    w_left: np.ndarray
    w_right: np.ndarray
    length_m: float
    source: dict

    @property
    def width_m(self) -> float:
        return float(np.min(self.w_left + self.w_right))

    @property
    def ds(self) -> float:
        return self.length_m / len(self.s)

    @property
    def turns(self) -> int:
        """Net number of left turns per lap (1 counter-clockwise, -1 clockwise, 0 figure-eight)."""
        return int(round((self.psi[-1] - self.psi[0]) / (2 * math.pi)))

    @cached_property
    def _closed(self) -> tuple[np.ndarray, ...]:
        # One extra sample at s = L so interpolation needs no special case at the wrap.
        psi_end = self.psi[0] + 2 * math.pi * self.turns
        return (np.append(self.x, self.x[0]), np.append(self.y, self.y[0]),
                np.append(self.psi, psi_end), np.append(self.kappa, self.kappa[0]))

    @cached_property
    def _tree(self) -> cKDTree:
        return cKDTree(np.column_stack([self.x, self.y]))

    @cached_property
    def _closed_lists(self) -> tuple[list[float], ...]:
        # The same samples as Python floats, with the heading's cos and sin: one point at a time
        # (the loop's 50 Hz progress) is ~10x cheaper without numpy's per-call overhead.
        x, y, psi, kappa = self._closed
        return x.tolist(), y.tolist(), psi.tolist(), kappa.tolist(), np.cos(psi).tolist(), np.sin(psi).tolist()

    def _interp1(self, s: float) -> tuple[float, float, float, float]:
        """`interp` of one s, in plain floats (the same Hermite formulas)."""
        x, y, psi, kappa, c, sn = self._closed_lists
        length, ds = self.length_m, self.ds
        lap = math.floor(s / length)
        u = (s - lap * length) / ds
        i = min(int(u), len(x) - 2)
        t = u - i
        t2, t3 = t * t, t * t * t
        h00, h10 = 2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * ds
        h01, h11 = -2 * t3 + 3 * t2, (t3 - t2) * ds
        px = h00 * x[i] + h10 * c[i] + h01 * x[i + 1] + h11 * c[i + 1]
        py = h00 * y[i] + h10 * sn[i] + h01 * y[i + 1] + h11 * sn[i + 1]
        ppsi = psi[i] + t * (psi[i + 1] - psi[i]) + 2 * math.pi * self.turns * lap
        pk = kappa[i] + t * (kappa[i + 1] - kappa[i])
        return px, py, ppsi, pk

    def interp(self, s):
        """Centerline (x, y, psi, kappa) at any s; psi gains 2 pi turns per lap."""
        if np.ndim(s) == 0:
            return self._interp1(float(s))
        s_in = np.asarray(s, dtype=float)
        lap = np.floor(s_in / self.length_m)
        u = (s_in - lap * self.length_m) / self.ds
        i = np.minimum(u.astype(int), len(self.s) - 1)
        t = u - i
        x, y, psi, kappa = self._closed
        # Cubic Hermite in position with the heading as tangent: exact to O(ds^4) on arcs,
        # so projection and plotting do not see the chords between samples.
        h00, h10 = 2 * t**3 - 3 * t**2 + 1, (t**3 - 2 * t**2 + t) * self.ds
        h01, h11 = -2 * t**3 + 3 * t**2, (t**3 - t**2) * self.ds
        px = h00 * x[i] + h10 * np.cos(psi[i]) + h01 * x[i + 1] + h11 * np.cos(psi[i + 1])
        py = h00 * y[i] + h10 * np.sin(psi[i]) + h01 * y[i + 1] + h11 * np.sin(psi[i + 1])
        ppsi = psi[i] + t * (psi[i + 1] - psi[i]) + 2 * math.pi * self.turns * lap
        pk = kappa[i] + t * (kappa[i + 1] - kappa[i])
        return tuple(_scalar_or_array(a, s) for a in (px, py, ppsi, pk))

    def project(self, x, y, s_hint=None, window_m=None):
        """Nearest centerline point: (s in [0, L), e_lat left positive)."""
        qx, qy = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        shape, qx, qy = qx.shape, qx.ravel(), qy.ravel()
        m = len(self.s)
        if s_hint is None:
            # The nearest samples bracket the nearest chord; a few of them cover the case of
            # two branches of the track at almost the same distance.
            _, near = self._tree.query(np.column_stack([qx, qy]), k=min(4, m))
            near = np.asarray(near).reshape(len(qx), -1)
            cand = np.concatenate([near, near - 1], axis=1) % m
        else:
            # A 100 Hz caller knows where it was: search only the window around the hint.
            k = min(int(math.ceil((1.0 if window_m is None else window_m) / self.ds)), m // 2)
            hint = np.broadcast_to(np.asarray(s_hint, float), shape).ravel()
            i0 = np.floor(np.mod(hint, self.length_m) / self.ds).astype(int)
            cand = (i0[:, None] + np.arange(-k, k + 1)[None, :]) % m
        # Foot point on each candidate chord, keep the closest.
        ax, ay = self.x[cand], self.y[cand]
        dx, dy = self.x[(cand + 1) % m] - ax, self.y[(cand + 1) % m] - ay
        t = ((qx[:, None] - ax) * dx + (qy[:, None] - ay) * dy) / np.maximum(dx**2 + dy**2, 1e-300)
        t = np.clip(t, 0.0, 1.0)
        d2 = (ax + t * dx - qx[:, None]) ** 2 + (ay + t * dy - qy[:, None]) ** 2
        j = np.argmin(d2, axis=1)
        rows = np.arange(len(qx))
        s = (cand[rows, j] + t[rows, j]) * self.ds
        if np.ndim(x) == 0 and np.ndim(y) == 0:
            return self._refine1(float(qx[0]), float(qy[0]), float(s[0]))
        # Two Newton steps on the smooth curve remove the chord's sagitta from s and e_lat.
        for _ in range(2):
            cx, cy, cpsi, ck = self.interp(s)
            ex, ey = qx - cx, qy - cy
            e = -np.sin(cpsi) * ex + np.cos(cpsi) * ey
            step = (np.cos(cpsi) * ex + np.sin(cpsi) * ey) / np.maximum(1.0 - ck * e, 0.1)
            s = s + np.clip(step, -self.ds, self.ds)
        cx, cy, cpsi, _ = self.interp(s)
        e = -np.sin(cpsi) * (qx - cx) + np.cos(cpsi) * (qy - cy)
        s = np.mod(s, self.length_m)
        s = np.where(s >= self.length_m, 0.0, s)  # mod of a tiny negative rounds up to L
        return _scalar_or_array(s.reshape(shape), x), _scalar_or_array(e.reshape(shape), x)

    def _refine1(self, qx: float, qy: float, s: float) -> tuple[float, float]:
        """`project`'s Newton steps for one point, in plain floats."""
        for _ in range(2):
            cx, cy, cpsi, ck = self._interp1(s)
            ex, ey = qx - cx, qy - cy
            e = -math.sin(cpsi) * ex + math.cos(cpsi) * ey
            step = (math.cos(cpsi) * ex + math.sin(cpsi) * ey) / max(1.0 - ck * e, 0.1)
            s += min(max(step, -self.ds), self.ds)
        cx, cy, cpsi, _ = self._interp1(s)
        e = -math.sin(cpsi) * (qx - cx) + math.cos(cpsi) * (qy - cy)
        s = s % self.length_m
        return (0.0 if s >= self.length_m else s), e

    def boundaries(self) -> tuple[np.ndarray, np.ndarray]:
        nx, ny = -np.sin(self.psi), np.cos(self.psi)
        left = np.column_stack([self.x + self.w_left * nx, self.y + self.w_left * ny])
        right = np.column_stack([self.x - self.w_right * nx, self.y - self.w_right * ny])
        return left, right

    def to_dict(self) -> dict:
        return {"name": self.name, **self.source}


# --- building ------------------------------------------------------------------------------


def _n_samples(length: float, ds: float) -> int:
    if not (math.isfinite(ds) and ds > 0):
        raise TrackError(f"track: ds must be a positive number, got {ds!r}")
    m = int(round(length / ds))
    if m < 8:
        raise TrackError(f"track: {length:.3f} m at ds = {ds} m gives only {m} samples; use a smaller ds")
    if m > MAX_SAMPLES:
        raise TrackError(f"track: {length:.1f} m at ds = {ds} m needs {m} samples, more than {MAX_SAMPLES}")
    return m


def _check_width(width_m) -> float:
    if isinstance(width_m, bool) or not isinstance(width_m, (int, float, np.floating)) \
            or not (math.isfinite(width_m) and width_m > 0):
        raise TrackError("track: 'width_m' must be a positive number")
    if width_m > MAX_ABS_M:
        raise TrackError(f"track: 'width_m' is out of range (at most {MAX_ABS_M:g} m)")
    return float(width_m)


def track_from_segments(segments, width_m: float, name: str = "track", ds: float = 0.01) -> Track:
    """Integrate [length_m, radius_m] segments from the origin heading +x (arcs exactly)."""
    seg = np.asarray(segments, dtype=float)
    if seg.ndim != 2 or seg.shape[1] != 2 or len(seg) == 0:
        raise TrackError("track: 'segments' must be a non-empty list of [length_m, radius_m] pairs")
    if len(seg) > MAX_INPUT_POINTS:
        raise TrackError(f"track: {len(seg)} segments, more than the {MAX_INPUT_POINTS} allowed")
    if not np.all(np.isfinite(seg)):
        raise TrackError("track: segments contain NaN or infinite values")
    if np.any(np.abs(seg) > MAX_ABS_M):
        raise TrackError(f"track: a segment length or radius is out of range (at most {MAX_ABS_M:g} m)")
    if np.any(seg[:, 0] <= 0):
        i = int(np.argmax(seg[:, 0] <= 0))
        raise TrackError(f"track: segment {i} has length {seg[i, 0]:g} m; lengths must be positive")
    width = _check_width(width_m)
    lengths = seg[:, 0]
    k_seg = np.divide(1.0, seg[:, 1], out=np.zeros(len(seg)), where=seg[:, 1] != 0)
    # Start pose of every segment, integrated in closed form (an arc is a circle, not steps).
    psi0 = np.concatenate([[0.0], np.cumsum(k_seg * lengths)])
    x0, y0 = np.zeros(len(seg) + 1), np.zeros(len(seg) + 1)
    for i, (l, k) in enumerate(zip(lengths, k_seg)):
        dx, dy = _arc(psi0[i], k, l)
        x0[i + 1], y0[i + 1] = x0[i] + dx, y0[i] + dy
    gap = math.hypot(x0[-1], y0[-1])
    turns = round(psi0[-1] / (2 * math.pi))
    dpsi = psi0[-1] - 2 * math.pi * turns
    if gap > CLOSE_POS_M or abs(dpsi) > CLOSE_PSI_RAD:
        raise TrackError(
            f"track is not closed: the segments end {gap:.3f} m from the start with heading "
            f"{math.degrees(dpsi):+.2f} deg off (allowed {CLOSE_POS_M} m, {CLOSE_PSI_RAD} rad)"
        )
    length = float(lengths.sum())
    m = _n_samples(length, ds)
    s = np.arange(m) * (length / m)
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(seg) - 1)
    dx, dy = _arc(psi0[i], k_seg[i], s - cum[i])
    # The residual closure error (< 1 cm) is spread along s so the samples are exactly periodic.
    frac = s / length
    x = x0[i] + dx - frac * x0[-1]
    y = y0[i] + dy - frac * y0[-1]
    psi = psi0[i] + k_seg[i] * (s - cum[i]) - frac * dpsi
    src = {"width_m": width, "segments": seg.tolist()}
    return Track(name, s, x, y, psi, k_seg[i], np.full(m, width / 2), np.full(m, width / 2), length, src)


def _arc(psi0, k, l):
    """Displacement along a constant-curvature piece (k = 0 is a straight)."""
    psi0, k, l = np.broadcast_arrays(*(np.asarray(a, float) for a in (psi0, k, l)))
    straight = np.abs(k) < 1e-12
    ks = np.where(straight, 1.0, k)
    dx = np.where(straight, l * np.cos(psi0), (np.sin(psi0 + k * l) - np.sin(psi0)) / ks)
    dy = np.where(straight, l * np.sin(psi0), (np.cos(psi0) - np.cos(psi0 + k * l)) / ks)
    return dx, dy


def track_from_points(points, width_m: float | None, name: str = "track", ds: float = 0.01,
                      w_left=None, w_right=None) -> Track:
    """Periodic cubic spline through control points, resampled uniformly by arc length."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise TrackError("track: 'points' must be a list of [x_m, y_m] pairs")
    if len(p) > MAX_INPUT_POINTS:
        raise TrackError(f"track: {len(p)} points, more than the {MAX_INPUT_POINTS} allowed")
    if (w_left is None) != (w_right is None):
        raise TrackError("track: 'w_left_m' and 'w_right_m' must be given together")
    per_point = w_left is not None
    if per_point and width_m is not None:
        raise TrackError("track: give either 'width_m' or 'w_left_m'/'w_right_m', not both")
    if per_point:
        wl, wr = np.asarray(w_left, dtype=float), np.asarray(w_right, dtype=float)
        if wl.shape != (len(p),) or wr.shape != (len(p),):
            raise TrackError(f"track: 'w_left_m' and 'w_right_m' need one value per point ({len(p)})")
        if not (np.all(np.isfinite(wl)) and np.all(np.isfinite(wr))):
            raise TrackError("track: per-point widths contain NaN or infinite values")
        if np.any(wl <= 0) or np.any(wr <= 0):
            raise TrackError("track: per-point widths must be positive")
    else:
        wl = wr = np.full(len(p), _check_width(width_m) / 2)
    if not np.all(np.isfinite(p)):
        raise TrackError("track: points contain NaN or infinite values")
    if np.any(np.abs(p) > MAX_ABS_M) or np.any(wl > MAX_ABS_M) or np.any(wr > MAX_ABS_M):
        raise TrackError(f"track: a point or width is out of range (at most {MAX_ABS_M:g} m)")
    # A closed polygon is often written with the first point repeated at the end.
    if len(p) > 1 and np.allclose(p[0], p[-1], rtol=0, atol=1e-9):
        p, wl, wr = p[:-1], wl[:-1], wr[:-1]
    if len(p) < 4:
        raise TrackError(f"track: a closed spline needs at least 4 distinct points, got {len(p)}")
    chord = np.hypot(*np.diff(np.vstack([p, p[:1]]), axis=0).T)
    if np.any(chord <= 1e-9 * max(chord.max(), 1e-300)):
        i = int(np.argmin(chord))
        raise TrackError(f"track: points {i} and {(i + 1) % len(p)} coincide")
    sv = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if sv[1] <= 1e-9 * sv[0]:
        raise TrackError("track is degenerate: all points lie on one line")
    # Chord-length parameter keeps the spline's speed near 1, so it does not overshoot.
    u = np.concatenate([[0.0], np.cumsum(chord)])
    spline = CubicSpline(u, np.vstack([p, p[:1]]), bc_type="periodic")
    fine = np.linspace(0.0, u[-1], min(max(16 * len(p), 8 * int(u[-1] / ds) + 1), 4_000_000))
    speed = np.hypot(*spline(fine, 1).T)
    s_fine = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(fine))])
    length = float(s_fine[-1])
    m = _n_samples(length, ds)
    s = np.arange(m) * (length / m)
    t = np.interp(s, s_fine, fine)
    (x, y), (d1x, d1y), (d2x, d2y) = spline(t).T, spline(t, 1).T, spline(t, 2).T
    psi = np.unwrap(np.arctan2(d1y, d1x))
    kappa = (d1x * d2y - d1y * d2x) / np.hypot(d1x, d1y) ** 3
    # Widths are linear between control points: a spline could overshoot below zero.
    wl_s = np.interp(t, u, np.append(wl, wl[0]))
    wr_s = np.interp(t, u, np.append(wr, wr[0]))
    if not all(np.all(np.isfinite(a)) for a in (x, y, psi, kappa)):
        raise TrackError("track: the spline through these points is not finite (points too far apart or too close)")
    src = {"points": p.tolist()}
    if per_point:
        src.update(w_left_m=wl.tolist(), w_right_m=wr.tolist())
    else:
        src["width_m"] = float(width_m)
    return Track(name, s, x, y, psi, kappa, wl_s, wr_s, length, src)


def track_from_dict(data: dict, name: str | None = None) -> Track:
    """Build from a JSON-like description with 'segments' or 'points' (types checked)."""
    d = check_track_dict(data)
    name = name if name is not None else d.get("name", "track")
    extra = {"description": d["description"]} if "description" in d else {}
    if "segments" in d:
        t = track_from_segments(d["segments"], d["width_m"], name=name)
    else:
        t = track_from_points(d["points"], d.get("width_m"), name=name,
                              w_left=d.get("w_left_m"), w_right=d.get("w_right_m"))
    return Track(t.name, t.s, t.x, t.y, t.psi, t.kappa, t.w_left, t.w_right, t.length_m,
                 {**extra, **t.source})


def load_track(path: str | Path) -> Track:
    """A track file: JSON (segments or points) or a TUMFTM .csv, by suffix."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return load_track_csv(path)
    data = read_track_json(path)
    has_name = isinstance(data, dict) and "name" in data
    return track_from_dict(data, name=None if has_name else path.stem)


def load_track_csv(path: str | Path) -> Track:
    return track_from_dict(read_track_csv(path), name=Path(path).stem)


def save_track_csv(track: Track, path: str | Path) -> None:
    """The sampled centerline with per-sample widths (TUMFTM columns)."""
    write_track_csv(path, track.x, track.y, track.w_right, track.w_left)
