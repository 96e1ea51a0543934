"""The MPC's reference z^d (eq. zd): the raceline sampled ahead by its own speed profile.

At each solve the nearest raceline point to the robot is found, and the N+1 reference
states are the raceline's states at the times t(s0) + i dt of its own timing law t(s), so
the reference moves along the line at the optimized speed (sec. Optimal Control Problem).
"""

from __future__ import annotations

import math

import numpy as np


class RacelineReference:
    """Periodic sampler of a closed raceline given as arrays over its arc length."""

    def __init__(self, s, x, y, psi, v, t, length_m: float, lap_time_s: float):
        self.s = np.asarray(s, dtype=float)
        self.x = np.asarray(x, dtype=float)
        self.y = np.asarray(y, dtype=float)
        self.psi = np.asarray(psi, dtype=float)
        self.v = np.asarray(v, dtype=float)
        self.t = np.asarray(t, dtype=float)
        self.length = float(length_m)
        self.lap_time = float(lap_time_s)
        # Heading gained per lap (2 pi per turn), so psi stays continuous across laps.
        self.turn = 2 * math.pi * round((self.psi[-1] - self.psi[0]) / (2 * math.pi))
        self._sx = np.append(self.s, self.length)
        self._tx = np.append(self.t, self.lap_time)
        self._xx = np.append(self.x, self.x[0])
        self._yx = np.append(self.y, self.y[0])
        self._px = np.append(self.psi, self.psi[0] + self.turn)
        self._vx = np.append(self.v, self.v[0])

    @classmethod
    def from_raceline(cls, rl) -> "RacelineReference":
        return cls(rl.s, rl.x, rl.y, rl.psi, rl.v, rl.t, rl.length_m, rl.lap_time_s)

    def at(self, s) -> dict[str, np.ndarray]:
        """Raceline states at arc length(s) s (any real; laps wrap, psi continues)."""
        s = np.asarray(s, dtype=float)
        laps = np.floor(s / self.length)
        sm = s - laps * self.length
        return {
            "x": np.interp(sm, self._sx, self._xx),
            "y": np.interp(sm, self._sx, self._yx),
            "psi": np.interp(sm, self._sx, self._px) + laps * self.turn,
            "v": np.interp(sm, self._sx, self._vx),
            "t": np.interp(sm, self._sx, self._tx) + laps * self.lap_time,
        }

    def s_at_time(self, t) -> np.ndarray:
        """Inverse of the timing law t(s), periodic."""
        t = np.asarray(t, dtype=float)
        laps = np.floor(t / self.lap_time)
        return np.interp(t - laps * self.lap_time, self._tx, self._sx) + laps * self.length

    def nearest(self, x: float, y: float, s_hint: float | None = None, window_m: float = 1.5) -> tuple[float, float]:
        """(s, signed lateral error, left positive) of the nearest raceline point.

        With a hint only +-window_m around it is searched: the robot cannot jump, and a
        global search could snap to the other leg of the track where two legs run close.
        """
        n = len(self.s)
        if s_hint is None:
            idx = np.arange(n)
        else:
            ds = self.length / n
            k0 = int(round((s_hint % self.length) / ds))
            w = int(math.ceil(window_m / ds))
            idx = np.arange(k0 - w, k0 + w + 1) % n
        d2 = (self.x[idx] - x) ** 2 + (self.y[idx] - y) ** 2
        k = idx[int(np.argmin(d2))]
        best = None
        for a in ((k - 1) % n, k):
            b = (a + 1) % n
            p0 = np.array([self.x[a], self.y[a]])
            seg = np.array([self.x[b], self.y[b]]) - p0
            seg_len2 = float(seg @ seg)
            u = 0.0 if seg_len2 == 0 else float(np.clip((np.array([x, y]) - p0) @ seg / seg_len2, 0.0, 1.0))
            q = p0 + u * seg
            d = np.array([x, y]) - q
            dist2 = float(d @ d)
            if best is None or dist2 < best[0]:
                seg_len = math.sqrt(seg_len2) or 1.0
                e = (seg[0] * d[1] - seg[1] * d[0]) / seg_len
                s_end = self.s[b] if b != 0 else self.length
                best = (dist2, self.s[a] + u * (s_end - self.s[a]), e)
        s_out = best[1] % self.length
        if s_hint is not None:  # keep s continuous with the hint (unwrapped progress)
            s_out += self.length * round((s_hint - s_out) / self.length)
        return float(s_out), float(best[2])

    def horizon(self, s0: float, n: int, dt: float) -> np.ndarray:
        """(4, n+1) reference [x_d, y_d, psi_d, v_d] from s0 on, dt apart by the speed profile."""
        t0 = float(self.at(s0)["t"])
        s = self.s_at_time(t0 + dt * np.arange(n + 1))
        r = self.at(s)
        return np.vstack([r["x"], r["y"], r["psi"], r["v"]])
