// Lap geometry from 50 Hz telemetry columns: per-lap slices against distance, time at a
// distance, sector times and the delta-time trace. Pure functions, arrays in and out.

// Plotted channels in their view units: `scale` turns the data's unit (the API's, SI: roll in
// rad) into the view's (roll in degrees, the product's convention for every human view);
// `minSpan` is the smallest y span a plot gives the channel (in view units), so a flat trace
// (a roll OFF run's roll, exactly 0) is drawn as flat instead of auto-ranged to 0-100;
// `axis` the y axis's label (short: it runs along a plot 220 px high); `digits` the decimals of
// every value shown of it (a plot's legend and the readout beside it: one rounding rule).
export const DEG = 180 / Math.PI;
export const CHANNELS = {
  v: { label: "Speed v [m/s]", axis: "v [m/s]", signed: false, minSpan: 0.5, digits: 2 },
  ltr: { label: "LTR [-]", axis: "LTR [-]", signed: true, minSpan: 0.1, digits: 3 },
  theta: { label: "Roll θ [deg]", axis: "θ [deg]", signed: true, scale: DEG, minSpan: 4, digits: 2 },
  a_y: { label: "Lateral acceleration a_y [m/s²]", axis: "a_y [m/s²]", signed: true, minSpan: 0.5, digits: 2 },
};

// One value of channel ch in its view unit (unknown channels pass through).
export function toView(ch, value) {
  const k = CHANNELS[ch] && CHANNELS[ch].scale;
  return k && value !== null && value !== undefined ? value * k : value;
}

// "1 lap", "2 laps", "0 laps".
export function lapsText(n) {
  return `${n} lap${n === 1 ? "" : "s"}`;
}

// Whether a cell shows its column's best (smallest) value at the shown precision: every lap
// that ties it (3.844 s in four laps) is the best, not only the one whose unrounded time is
// smallest. Returns a predicate of a value.
export function bestShown(values, digits = 3) {
  const finite = values.filter(Number.isFinite);
  if (!finite.length) return () => false;
  const best = Math.min(...finite).toFixed(digits);
  return (v) => Number.isFinite(v) && v.toFixed(digits) === best;
}

// Running maximum of the unwrapped progress: noise can make it dip, distance never does.
function monotone(p) {
  const out = new Float64Array(p.length);
  let m = -Infinity;
  for (let i = 0; i < p.length; i++) { m = Math.max(m, p[i]); out[i] = m; }
  return out;
}

// Linear interpolation of y at x on increasing xs (clamped to the ends).
export function interp(xs, ys, x) {
  const n = xs.length;
  if (!n) return NaN;
  if (x <= xs[0]) return ys[0];
  if (x >= xs[n - 1]) return ys[n - 1];
  let lo = 0, hi = n - 1;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] < x) lo = mid; else hi = mid;
  }
  const dx = xs[hi] - xs[lo];
  return dx > 0 ? ys[lo] + ((x - xs[lo]) / dx) * (ys[hi] - ys[lo]) : ys[hi];
}

// A run's telemetry prepared for lap work. samples: {t, lap, progress_m, v, ...} columns;
// laps: the API's lap rows (completed laps); length: track length [m] (null: estimated).
export class RunTrace {
  constructor(samples, laps, length) {
    this.samples = samples;
    this.laps = laps;
    this.t = samples.t || [];
    this.p = monotone(samples.progress_m || []);
    this.length = length || null;
    this.index = new Map(); // lap number -> [i0, i1)
    const lapCol = samples.lap || [];
    for (let i = 0; i < lapCol.length; i++) {
      const k = lapCol[i];
      const r = this.index.get(k);
      if (r) r[1] = i + 1; else this.index.set(k, [i, i + 1]);
    }
  }

  lapNumbers() { return this.laps.map((l) => l.lap); }

  fastestLap() {
    let best = null;
    for (const l of this.laps) if (best === null || l.time_s < best.time_s) best = l;
    return best ? best.lap : null;
  }

  // Progress where lap k starts: (k - 1) L, or the lap's first sample when L is unknown.
  lapStart(k) {
    if (this.length) return (k - 1) * this.length;
    const r = this.index.get(k);
    return r ? this.p[r[0]] : 0;
  }

  timeAt(progress) { return interp(this.p, this.t, progress); }

  // Columns of lap k against the distance travelled in the lap (progress_m - lap start);
  // CHANNELS columns in their view units (roll in degrees), other columns as stored.
  lap(k, channels = Object.keys(CHANNELS)) {
    const r = this.index.get(k);
    if (!r) return null;
    const [i0, i1] = r;
    const s0 = this.lapStart(k);
    const out = { s: [], t: [], x: this.samples.x.slice(i0, i1), y: this.samples.y.slice(i0, i1) };
    const t0 = this.timeAt(s0);
    for (let i = i0; i < i1; i++) { out.s.push(this.samples.progress_m[i] - s0); out.t.push(this.t[i] - t0); }
    for (const c of channels) {
      const col = (this.samples[c] || []).slice(i0, i1);
      out[c] = CHANNELS[c] && CHANNELS[c].scale ? col.map((v) => toView(c, v)) : col;
    }
    return out;
  }

  // Index of the sample in force at time t (the last one at or before t; clamped to the run).
  indexAt(t) {
    const ts = this.t, n = ts.length;
    if (!n || t <= ts[0]) return 0;
    if (t >= ts[n - 1]) return n - 1;
    let lo = 0, hi = n - 1;
    while (hi - lo > 1) {
      const mid = (lo + hi) >> 1;
      if (ts[mid] <= t) lo = mid; else hi = mid;
    }
    return lo;
  }

  // Distance into its lap of sample i (progress_m - the lap's start).
  distanceAt(i) { return this.samples.progress_m[i] - this.lapStart(this.samples.lap[i]); }

  lapTime(k) {
    const l = this.laps.find((x) => x.lap === k);
    return l ? l.time_s : null;
  }

  // Sector times of lap k: n sectors of equal distance; they add up to the lap time.
  sectors(k, n) {
    const lapTime = this.lapTime(k);
    const L = this.length;
    if (lapTime === null || !L) return null;
    const s0 = this.lapStart(k);
    const times = [];
    let prev = this.timeAt(s0), used = 0;
    for (let j = 1; j < n; j++) {
      const tj = this.timeAt(s0 + (j * L) / n);
      times.push(tj - prev);
      used += tj - prev;
      prev = tj;
    }
    times.push(lapTime - used);
    return times;
  }
}

// Delta time of lap ka of run a against lap kb of run b at equal distance: t_a(s) - t_b(s).
export function deltaTime(a, ka, b, kb, points = 500) {
  const L = Math.min(a.length || Infinity, b.length || Infinity);
  if (!Number.isFinite(L)) return { s: [], dt: [] };
  const sa = a.lapStart(ka), sb = b.lapStart(kb);
  const ta0 = a.timeAt(sa), tb0 = b.timeAt(sb);
  const s = [], dt = [];
  for (let i = 0; i <= points; i++) {
    const d = (i * L) / points;
    s.push(d);
    dt.push(a.timeAt(sa + d) - ta0 - (b.timeAt(sb + d) - tb0));
  }
  return { s, dt };
}

// Samples of the completed laps only (the ones the metrics use), as {col: array}.
export function completedSamples(samples, laps, cols) {
  const done = new Set(laps.map((l) => l.lap));
  const out = Object.fromEntries(cols.map((c) => [c, []]));
  const lapCol = samples.lap || [];
  const useAll = done.size === 0;
  for (let i = 0; i < lapCol.length; i++) {
    if (!useAll && !done.has(lapCol[i])) continue;
    for (const c of cols) out[c].push(samples[c][i]);
  }
  return out;
}
