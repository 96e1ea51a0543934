// Linked uPlot plots (charts.js overlayPlot builds them and re-exports linkGroup): plots made
// with the same `sync` key share one cursor (matched by x value, so laps of different lengths
// line up) and one x range (MoTeC/AiM behaviour: zoom one, all follow). Other views (track
// maps, replay) listen with onCursor / onZoom and drive the plots with setCursorX / setZoom /
// resetZoom. Also: a joined curve's legend value between its own samples, and y ranges with
// a minimum span.
const groups = new Map(); // key -> group state

function group(key) {
  let g = groups.get(key);
  if (!g) {
    // range: the shared x range, null while not zoomed (every plot then shows all the group's data).
    // settled: plots past their first draw; before it, their own autoscale is nobody's zoom.
    g = { plots: new Set(), settled: new WeakSet(), cursor: new Set(), zoom: new Set(), busy: false, x: null, range: null };
    groups.set(key, g);
  }
  return g;
}

// The x extent of all the group's data: every plot gets the same one on reset, not its own.
function fullRange(g) {
  let min = Infinity, max = -Infinity;
  for (const u of g.plots) {
    const xs = u.data[0];
    if (xs && xs.length) { min = Math.min(min, xs[0]); max = Math.max(max, xs[xs.length - 1]); }
  }
  return Number.isFinite(min) ? { min, max } : null;
}

function applyRange(g, range, src) {
  g.range = range;
  const r = range || fullRange(g);
  if (!r) return;
  g.busy = true;
  try {
    for (const u of g.plots) if (u.scales.x.min !== r.min || u.scales.x.max !== r.max) u.setScale("x", { min: r.min, max: r.max });
  } finally { g.busy = false; }
  for (const fn of g.zoom) fn(r.min, r.max, src);
}

function notifyCursor(g, x, src) {
  // Every synced plot reports the one cursor, at the same x up to rounding: tell listeners once.
  const span = g.plots.size ? (([...g.plots][0].scales.x.max - [...g.plots][0].scales.x.min) || 1) : 1;
  if (x === null ? g.x === null : g.x !== null && Math.abs(x - g.x) <= span * 1e-9) return;
  g.x = x;
  for (const fn of g.cursor) fn(x, src);
}

export function linkGroup(key) {
  const g = group(key);
  return {
    // fn(x, plot): x on the shared axis, null when the cursor left; plot: the source, null when set here.
    onCursor(fn) { g.cursor.add(fn); return () => g.cursor.delete(fn); },
    // fn(min, max, plot): the range every plot now shows.
    onZoom(fn) { g.zoom.add(fn); return () => g.zoom.delete(fn); },
    // x: a value on the shared axis, or null to hide the cursor.
    setCursorX(x) {
      const v = x === null || x === undefined || !Number.isFinite(x) ? null : x;
      g.busy = true;
      try {
        for (const u of g.plots) {
          const { min, max } = u.scales.x;
          const left = v === null || v < min || v > max ? -10 : u.valToPos(v, "x");
          // no pub: each plot is placed here, at its own pixel for v
          u.setCursor({ left, top: u.cursor.top > 0 ? u.cursor.top : 10 }, true, false);
        }
      } finally { g.busy = false; }
      g.x = v;
      for (const fn of g.cursor) fn(v, null);
    },
    setZoom(min, max) { if (Number.isFinite(min) && Number.isFinite(max) && max > min) applyRange(g, { min, max }, null); },
    resetZoom() { applyRange(g, null, null); },
    get cursorX() { return g.x; },
    get range() { return g.range ? { ...g.range } : fullRange(g); },
    get zoomed() { return g.range !== null; },
    get plots() { return [...g.plots]; },
  };
}

function syncHooks(g) {
  return {
    init: [(u) => g.plots.add(u)],
    destroy: [(u) => g.plots.delete(u)],
    setCursor: [(u) => {
      if (g.busy) return;
      const left = u.cursor.left;
      notifyCursor(g, left === undefined || left === null || left < 0 ? null : u.posToVal(left, "x"), u);
    }],
    // A new plot (or one redrawn: a live run's next lap) joins at the group's range: the zoom,
    // or all the group's data, so every plot shows the same distances.
    draw: [(u) => {
      if (g.settled.has(u)) return;
      g.settled.add(u);
      // after this draw: a scale change made inside uPlot's draw hook did not take
      queueMicrotask(() => { if (g.plots.has(u)) applyRange(g, g.range, null); });
    }],
    setScale: [(u, scaleKey) => {
      if (scaleKey !== "x" || g.busy || !g.settled.has(u)) return;
      // A user's zoom (drag) or reset (double-click) on u: the others follow; covering all the
      // data counts as not zoomed.
      const { min, max } = u.scales.x;
      const full = fullRange(g);
      applyRange(g, full && min <= full.min && max >= full.max ? null : { min, max }, u);
    }],
  };
}

// uPlot.join leaves nulls where another curve has a sample: the legend's value of a curve at
// such an index is interpolated between its neighbours instead of shown as missing.
export function valueAt(u, si, idx) {
  const xs = u.data[0], ys = u.data[si];
  if (idx === null || idx === undefined || !ys) return null;
  if (ys[idx] !== null && ys[idx] !== undefined) return ys[idx];
  let lo = idx - 1, hi = idx + 1;
  while (lo >= 0 && (ys[lo] === null || ys[lo] === undefined)) lo--;
  while (hi < ys.length && (ys[hi] === null || ys[hi] === undefined)) hi++;
  if (lo < 0 || hi >= ys.length) return null;
  return ys[lo] + ((xs[idx] - xs[lo]) / (xs[hi] - xs[lo])) * (ys[hi] - ys[lo]);
}

// A curve's value at x on the shared axis, between its own samples around x (skipping the
// nulls uPlot.join left for the other curves); null outside the curve. At the cursor's x this
// is what the run page's readout shows: one value, so one rounding of it, for both.
export function valueAtX(u, si, x) {
  const xs = u.data[0], ys = u.data[si];
  if (x === null || x === undefined || !Number.isFinite(x) || !ys || !xs.length) return null;
  let lo = 0, hi = xs.length - 1;
  if (x < xs[lo] || x > xs[hi]) return null;
  while (hi - lo > 1) {
    const mid = (lo + hi) >> 1;
    if (xs[mid] <= x) lo = mid; else hi = mid;
  }
  const n = ys.length, ok = (i) => ys[i] !== null && ys[i] !== undefined;
  let a = lo;
  while (a >= 0 && !ok(a)) a--;
  let b = xs[lo] === x ? lo : hi;
  while (b < n && !ok(b)) b++;
  if (a >= 0 && xs[a] === x) return ys[a];
  if (b < n && xs[b] === x) return ys[b];
  if (a < 0 || b >= n) return null;
  return ys[a] + ((x - xs[a]) / (xs[b] - xs[a])) * (ys[b] - ys[a]);
}

// The x under a plot's cursor (its own pixel on the shared axis), or null when it is away.
export function cursorX(u) {
  const left = u.cursor.left;
  return left === undefined || left === null || left < 0 ? null : u.posToVal(left, "x");
}

// y range with a minimum span: a flat channel (a roll OFF run's roll, exactly 0) otherwise
// gets uPlot's fallback range for zero data, 0 to 100; `minSpan` in the channel's units.
export function paddedRange(minSpan) {
  return (u, lo, hi) => {
    if (lo === null || hi === null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [-minSpan / 2, minSpan / 2];
    const mid = (lo + hi) / 2;
    const span = Math.max(hi - lo, minSpan);
    return [mid - span * 0.55, mid + span * 0.55];
  };
}

// A plot of group `key`: build(hooks) makes the uPlot with the group's hooks.
export function linkedPlot(key, build) {
  return build(syncHooks(group(key)));
}
