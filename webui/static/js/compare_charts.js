// Canvas drawing of the compare pages beyond canvas_plots.js and track_maps.js: a track map
// with both edges, the start line and the direction of travel under a colored path; the
// diverging gain/loss scale of delta time and its legend; overlaid histograms as shares of samples.
import { decimals, legendRow, prepare, ticks } from "./canvas_plots.js";
import { COLORS } from "./colors.js";
import { mapView } from "./track_maps.js";

const INK = COLORS.text, AXIS = COLORS.axis, GRID = COLORS.grid;

// --- delta-time colors ------------------------------------------------------------------

// Gain (ahead of the reference, dt < 0) green, loss red, white at 0; symmetric about 0 so
// equal colors mean equal seconds on either side.
const GAIN = [26, 150, 65], ZERO = [247, 247, 247], LOSS = [215, 48, 39];

function mix(a, b, f) {
  return `rgb(${a.map((v, i) => Math.round(v + f * (b[i] - v))).join(",")})`;
}

export function deltaScale(values) {
  let a = 0;
  for (const v of values) if (Number.isFinite(v)) a = Math.max(a, Math.abs(v));
  a = a > 1e-6 ? a : 0.01;
  return {
    lo: -a, hi: a,
    color: (v) => (!Number.isFinite(v) ? "#b8c0ca" : v < 0 ? mix(ZERO, GAIN, Math.min(1, -v / a)) : mix(ZERO, LOSS, Math.min(1, v / a))),
  };
}

export function deltaLegend(canvas, scale, label = "Δt to the reference [s]") {
  const { ctx, w } = prepare(canvas);
  const x0 = 70, x1 = w - 70, y = 6, hh = 14;
  for (let x = x0; x < x1; x++) {
    ctx.fillStyle = scale.color(scale.lo + ((x - x0) / (x1 - x0)) * (scale.hi - scale.lo));
    ctx.fillRect(x, y, 1.5, hh);
  }
  ctx.strokeStyle = AXIS; ctx.strokeRect(x0, y, x1 - x0, hh);
  ctx.fillStyle = INK; ctx.textBaseline = "top";
  ctx.textAlign = "right"; ctx.fillText(`${scale.lo.toFixed(2)} s`, x0 - 6, y);
  ctx.textAlign = "left"; ctx.fillText(`+${scale.hi.toFixed(2)} s`, x1 + 6, y);
  ctx.textAlign = "center";
  ctx.fillText("0", (x0 + x1) / 2, y + hh + 4);
  ctx.fillStyle = `rgb(${GAIN.join(",")})`; ctx.textAlign = "left"; ctx.fillText("◀ gain (ahead)", x0, y + hh + 4);
  ctx.fillStyle = `rgb(${LOSS.join(",")})`; ctx.textAlign = "right"; ctx.fillText("loss (behind) ▶", x1, y + hh + 4);
  ctx.fillStyle = INK; ctx.textAlign = "center"; ctx.fillText(label, (x0 + x1) / 2, y + hh + 20);
}

// --- the track map ----------------------------------------------------------------------

// [x0, x1, y0, y1] around track outlines (both edges) and paths, for maps at one scale.
export function outlineBounds(outlines = [], paths = []) {
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  const add = (x, y) => { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); };
  for (const o of outlines) if (o) for (const edge of [o.left, o.right]) for (const [x, y] of edge) add(x, y);
  for (const p of paths) if (p) for (let i = 0; i < p.x.length; i++) if (Number.isFinite(p.x[i])) add(p.x[i], p.y[i]);
  return Number.isFinite(x0) ? [x0, x1, y0, y1] : [0, 1, 0, 1];
}

// A closed subpath through pts (world metres) on the current path.
function ring(ctx, pts, X, Y) {
  pts.forEach(([x, y], i) => (i ? ctx.lineTo(X(x), Y(y)) : ctx.moveTo(X(x), Y(y))));
  ctx.closePath();
}

// The track (surface between its edges, both edges, the start line and an arrow along the
// direction of travel) with `path` {x, y, c} colored by scale.color(c) on top. Returns the
// map's projection (track_maps.js mapView), for markers on a layer above it (mapOverlay).
export function edgedTrackMap(canvas, { outline, path, scale, box, empty = "no samples" }) {
  const { ctx, w, h } = prepare(canvas);
  const view = mapView(w, h, box || outlineBounds([outline], [path]), 20);
  const { X, Y, k, pad } = view;
  ctx.lineCap = "round"; ctx.lineJoin = "round";
  if (outline) {
    // surface: the left edge forward, the right edge back (a ring for a closed track)
    ctx.fillStyle = "#eef1f4";
    ctx.beginPath(); ring(ctx, outline.left, X, Y); ring(ctx, outline.right, X, Y);
    ctx.fill("evenodd");
    ctx.strokeStyle = "#6b7785"; ctx.lineWidth = 1.5;
    ctx.beginPath(); ring(ctx, outline.left, X, Y); ctx.stroke();
    ctx.beginPath(); ring(ctx, outline.right, X, Y); ctx.stroke();
    ctx.strokeStyle = "#c3cad3"; ctx.lineWidth = 1; ctx.setLineDash([4, 4]);
    ctx.beginPath(); ring(ctx, outline.center, X, Y); ctx.stroke();
    ctx.setLineDash([]);
  }
  if (path && path.x.length) {
    ctx.lineWidth = 4;
    for (let i = 1; i < path.x.length; i++) {
      if (!Number.isFinite(path.x[i]) || !Number.isFinite(path.x[i - 1])) continue;
      ctx.strokeStyle = scale.color(path.c[i]);
      ctx.beginPath(); ctx.moveTo(X(path.x[i - 1]), Y(path.y[i - 1])); ctx.lineTo(X(path.x[i]), Y(path.y[i])); ctx.stroke();
    }
  } else {
    ctx.fillStyle = AXIS; ctx.textAlign = "center";
    ctx.fillText(empty, w / 2, h / 2);
  }
  if (outline) {
    const [sx, sy, psi] = outline.start;
    const nx = -Math.sin(psi), ny = Math.cos(psi);
    const hw = Math.hypot(outline.left[0][0] - sx, outline.left[0][1] - sy) || 0.5;
    // start/finish line across the track
    ctx.strokeStyle = INK; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(X(sx + hw * nx), Y(sy + hw * ny)); ctx.lineTo(X(sx - hw * nx), Y(sy - hw * ny)); ctx.stroke();
    // direction of travel: an arrow from the start line along the heading, beside the track
    const len = Math.max(28, 0.12 * Math.min(w, h)) / k, off = hw * 1.9;
    const ax = sx + off * nx, ay = sy + off * ny;
    const bx = ax + len * Math.cos(psi), by = ay + len * Math.sin(psi);
    ctx.strokeStyle = INK; ctx.fillStyle = INK; ctx.lineWidth = 2.5;
    ctx.beginPath(); ctx.moveTo(X(ax), Y(ay)); ctx.lineTo(X(bx), Y(by)); ctx.stroke();
    const ang = Math.atan2(-(Y(by) - Y(ay)), X(bx) - X(ax));
    ctx.save(); ctx.translate(X(bx), Y(by)); ctx.rotate(-ang);
    ctx.beginPath(); ctx.moveTo(4, 0); ctx.lineTo(-9, -6); ctx.lineTo(-9, 6); ctx.closePath(); ctx.fill();
    ctx.restore();
    ctx.textAlign = "left"; ctx.textBaseline = "bottom";
    ctx.fillText("start", X(ax) + 4, Y(ay) - 4);
  }
  // 1 m scale bar
  ctx.fillStyle = INK;
  ctx.fillRect(pad, h - pad, k, 2);
  ctx.textAlign = "left"; ctx.textBaseline = "bottom";
  ctx.fillText("1 m", pad, h - pad - 3);
  return view;
}

// --- histograms ---------------------------------------------------------------------------

// Overlaid histograms on shared bin edges: sets [{share (fractions), color, label}], drawn as
// translucent bars with a step outline; y in % of each set's samples.
export function histogramPlot(canvas, { edges, sets, xLabel = "" }) {
  const { ctx, w, h } = prepare(canvas);
  const m = { l: 58, r: 16, t: 30, b: 42 };
  if (!edges || edges.length < 2 || !sets.length) {
    ctx.fillStyle = AXIS; ctx.textAlign = "center"; ctx.fillText("no samples", w / 2, h / 2);
    return;
  }
  const lo = edges[0], hi = edges[edges.length - 1];
  let top = 0;
  for (const s of sets) for (const v of s.share) top = Math.max(top, v * 100);
  top = top > 0 ? top * 1.1 : 1;
  const X = (v) => m.l + ((v - lo) / (hi - lo || 1)) * (w - m.l - m.r);
  const Y = (v) => h - m.b - (v / top) * (h - m.t - m.b);
  ctx.strokeStyle = GRID; ctx.fillStyle = AXIS; ctx.lineWidth = 1;
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  const ty = ticks(0, top, 5), tx = ticks(lo, hi, 6);
  for (const v of ty.out) {
    ctx.beginPath(); ctx.moveTo(m.l, Y(v)); ctx.lineTo(w - m.r, Y(v)); ctx.stroke();
    ctx.fillText(`${v.toFixed(ty.step < 1 ? 1 : 0)}`, m.l - 6, Y(v));
  }
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const v of tx.out) {
    ctx.beginPath(); ctx.moveTo(X(v), m.t); ctx.lineTo(X(v), h - m.b); ctx.stroke();
    ctx.fillText(v.toFixed(decimals(tx.step)), X(v), h - m.b + 4);
  }
  ctx.strokeStyle = AXIS; ctx.strokeRect(m.l, m.t, w - m.l - m.r, h - m.t - m.b);
  ctx.textBaseline = "bottom"; ctx.fillText(xLabel, (m.l + w - m.r) / 2, h - 4);
  ctx.save(); ctx.translate(14, (m.t + h - m.b) / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "middle";
  ctx.fillText("share of samples [%]", 0, 0); ctx.restore();
  for (const s of sets) {
    ctx.globalAlpha = 0.22; ctx.fillStyle = s.color;
    s.share.forEach((v, i) => ctx.fillRect(X(edges[i]), Y(v * 100), X(edges[i + 1]) - X(edges[i]), Y(0) - Y(v * 100)));
    ctx.globalAlpha = 1; ctx.strokeStyle = s.color; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(X(edges[0]), Y(0));
    s.share.forEach((v, i) => { ctx.lineTo(X(edges[i]), Y(v * 100)); ctx.lineTo(X(edges[i + 1]), Y(v * 100)); });
    ctx.lineTo(X(edges[edges.length - 1]), Y(0)); ctx.stroke();
  }
  legendRow(ctx, m.l + 6, sets);
}
