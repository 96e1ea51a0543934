// Plots: uPlot (vendored, global `uPlot`) for traces against distance or time (linked by a
// sync key: charts_link.js); our own canvas drawing for the LTR-vs-a_y scatter, the track map
// colored by a channel with a marker layer on top, and heatmaps.

import { CONFIG } from "./api.js";
import { linkedPlot, paddedRange, valueAt } from "./charts_link.js";

// Run colours, the product's convention (server/reports/colors.py, CONFIG.colors): A / roll ON
// blue, B / roll OFF orange.
export const COLORS = { a: CONFIG.colors.a, b: CONFIG.colors.b, grid: "#d9dee5", axis: "#4a5563", text: "#1f2933" };
// the linked cursor and zoom (charts_link.js), here for the pages that import charts.js
export { linkGroup } from "./charts_link.js";

const FONT = "12px system-ui, -apple-system, Segoe UI, Roboto, sans-serif";

// --- uPlot ------------------------------------------------------------------------------

const plots = new WeakMap(); // container -> uPlot instance

function plotWidth(container) {
  return Math.max(240, Math.floor(container.clientWidth || container.parentElement.clientWidth || 480));
}

// Curves [{x, y, label, color, dash?}] drawn against a shared x axis (uPlot.join aligns them).
// sync: a linkGroup key (cursor + x zoom shared); minSpan: the y axis's smallest span.
export function overlayPlot(container, curves, { xLabel = "distance in lap [m]", yLabel = "", height = 220, xTime = false, sync = null, minSpan = null } = {}) {
  const old = plots.get(container);
  if (old) old.destroy();
  container.replaceChildren();
  const usable = curves.filter((c) => c.x && c.x.length);
  if (!usable.length) {
    container.append(Object.assign(document.createElement("p"), { className: "empty", textContent: "No samples." }));
    plots.delete(container);
    return null;
  }
  const data = usable.length === 1 ? [usable[0].x, usable[0].y] : uPlot.join(usable.map((c) => [c.x, c.y]));
  const opts = {
    width: plotWidth(container),
    height,
    scales: { x: { time: xTime }, ...(minSpan ? { y: { range: paddedRange(minSpan) } } : {}) },
    legend: { live: true },
    // synced plots: a vertical cursor only (a horizontal line at the mouse's height means
    // nothing in the other plots)
    cursor: { drag: { x: true, y: false }, ...(sync ? { y: false, sync: { key: sync, setSeries: false, scales: ["x", null] } } : {}) },
    axes: [
      { label: xLabel, stroke: COLORS.axis, grid: { stroke: COLORS.grid, width: 1 } },
      { label: yLabel, stroke: COLORS.axis, grid: { stroke: COLORS.grid, width: 1 }, size: 56 },
    ],
    series: [
      { label: xLabel, value: (u, v) => (v === null || v === undefined ? "–" : v.toFixed(2)) },
      ...usable.map((c) => ({
        label: c.label, stroke: c.color, width: c.width || 1.5, spanGaps: true, dash: c.dash,
        value: (u, v, si, idx) => {
          const w = v === null || v === undefined ? valueAt(u, si, idx) : v;
          return w === null || w === undefined ? "–" : w.toFixed(3);
        },
      })),
    ],
  };
  const u = sync ? linkedPlot(sync, (hooks) => new uPlot({ ...opts, hooks }, data, container)) : new uPlot(opts, data, container);
  plots.set(container, u);
  return u;
}

// A streaming plot (live telemetry): returns {push(x, ys), redraw()}.
export function livePlot(container, series, { xLabel = "t [s]", height = 220, keep = 1500 } = {}) {
  container.replaceChildren();
  const data = [[], ...series.map(() => [])];
  const opts = {
    width: plotWidth(container),
    height,
    scales: { x: { time: false }, ltr: { range: [-1, 1] } },
    axes: [
      { label: xLabel, stroke: COLORS.axis, grid: { stroke: COLORS.grid } },
      { label: series[0].label, stroke: COLORS.axis, grid: { stroke: COLORS.grid }, size: 56 },
      { label: series[1] ? series[1].label : "", scale: series[1] ? series[1].scale : "y", side: 1, stroke: COLORS.axis, grid: { show: false }, size: 56 },
    ],
    series: [{ label: xLabel }, ...series.map((s) => ({ label: s.label, stroke: s.color, scale: s.scale || "y", width: 1.5 }))],
  };
  const u = new uPlot(opts, data, container);
  plots.set(container, u);
  let pending = false;
  return {
    push(x, ys) {
      data[0].push(x);
      ys.forEach((y, i) => data[i + 1].push(y));
      if (data[0].length > keep) for (const col of data) col.splice(0, col.length - keep);
    },
    redraw() {
      if (pending) return;
      pending = true;
      requestAnimationFrame(() => { pending = false; u.setData(data); });
    },
  };
}

// Keep uPlot charts as wide as their containers.
const ro = new ResizeObserver((entries) => {
  for (const e of entries) {
    const u = plots.get(e.target);
    if (u) {
      const w = plotWidth(e.target);
      if (Math.abs(u.width - w) > 2) u.setSize({ width: w, height: u.height });
    }
  }
});
export function watchSize(container) { ro.observe(container); }

// --- canvas helpers ---------------------------------------------------------------------

// Size the canvas backing store to its CSS box (times devicePixelRatio); a 2-D context in CSS px.
export function prepare(canvas) {
  const ratio = window.devicePixelRatio || 1;
  const cssW = Math.max(200, Math.floor(canvas.clientWidth || canvas.width));
  const aspect = Number(canvas.dataset.aspect || canvas.height / canvas.width);
  if (!canvas.dataset.aspect) canvas.dataset.aspect = String(aspect);
  const cssH = Math.round(cssW * aspect);
  canvas.width = Math.round(cssW * ratio);
  canvas.height = Math.round(cssH * ratio);
  canvas.style.height = `${cssH}px`;
  const ctx = canvas.getContext("2d");
  ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
  ctx.clearRect(0, 0, cssW, cssH);
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, cssW, cssH);
  ctx.font = FONT;
  return { ctx, w: cssW, h: cssH };
}

function niceStep(span, count) {
  const raw = span / Math.max(1, count);
  const mag = 10 ** Math.floor(Math.log10(raw));
  const f = raw / mag;
  return (f < 1.5 ? 1 : f < 3 ? 2 : f < 7 ? 5 : 10) * mag;
}

export function ticks(lo, hi, count) {
  const step = niceStep(hi - lo || 1, count);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  return { out, step };
}

export function decimals(step) { return Math.max(0, -Math.floor(Math.log10(step) + 1e-9)); }

// Scatter points and lines with axes. sets: [{x, y, color, label}] (points),
// lines: [{x, y, color, label}] (binned means, drawn on top with markers).
export function scatterPlot(canvas, { sets = [], lines = [], xLabel = "", yLabel = "" }) {
  const { ctx, w, h } = prepare(canvas);
  const m = { l: 58, r: 16, t: 30, b: 42 };
  let xMax = 0, yMax = 0;
  for (const s of [...sets, ...lines]) {
    for (const v of s.x) if (Number.isFinite(v)) xMax = Math.max(xMax, v);
    for (const v of s.y) if (Number.isFinite(v)) yMax = Math.max(yMax, v);
  }
  xMax = xMax > 0 ? xMax * 1.04 : 1;
  yMax = yMax > 0 ? yMax * 1.08 : 1;
  const X = (v) => m.l + (v / xMax) * (w - m.l - m.r);
  const Y = (v) => h - m.b - (v / yMax) * (h - m.t - m.b);
  // grid and axes
  ctx.strokeStyle = COLORS.grid; ctx.fillStyle = COLORS.axis; ctx.lineWidth = 1;
  const tx = ticks(0, xMax, 6), ty = ticks(0, yMax, 5);
  ctx.textAlign = "center"; ctx.textBaseline = "top";
  for (const v of tx.out) {
    ctx.beginPath(); ctx.moveTo(X(v), m.t); ctx.lineTo(X(v), h - m.b); ctx.stroke();
    ctx.fillText(v.toFixed(decimals(tx.step)), X(v), h - m.b + 4);
  }
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  for (const v of ty.out) {
    ctx.beginPath(); ctx.moveTo(m.l, Y(v)); ctx.lineTo(w - m.r, Y(v)); ctx.stroke();
    ctx.fillText(v.toFixed(decimals(ty.step)), m.l - 6, Y(v));
  }
  ctx.strokeStyle = COLORS.axis;
  ctx.strokeRect(m.l, m.t, w - m.l - m.r, h - m.t - m.b);
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(xLabel, (m.l + w - m.r) / 2, h - 4);
  ctx.save(); ctx.translate(14, (m.t + h - m.b) / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "middle";
  ctx.fillText(yLabel, 0, 0); ctx.restore();
  // points
  for (const s of sets) {
    ctx.fillStyle = s.color; ctx.globalAlpha = 0.28;
    for (let i = 0; i < s.x.length; i++) {
      if (!Number.isFinite(s.x[i]) || !Number.isFinite(s.y[i])) continue;
      ctx.fillRect(X(s.x[i]) - 1.5, Y(s.y[i]) - 1.5, 3, 3);
    }
  }
  ctx.globalAlpha = 1;
  for (const s of lines) {
    ctx.strokeStyle = s.color; ctx.fillStyle = s.color; ctx.lineWidth = 2.5;
    ctx.beginPath();
    s.x.forEach((v, i) => (i ? ctx.lineTo(X(v), Y(s.y[i])) : ctx.moveTo(X(v), Y(s.y[i]))));
    ctx.stroke();
    s.x.forEach((v, i) => { ctx.beginPath(); ctx.arc(X(v), Y(s.y[i]), 4, 0, 2 * Math.PI); ctx.fill(); });
  }
  legendRow(ctx, m.l + 6, [...sets, ...lines]);
}

// A row of color swatches and labels above a plot, from x0; sets without a label are left out.
export function legendRow(ctx, x0, sets) {
  let lx = x0;
  ctx.textAlign = "left"; ctx.textBaseline = "middle";
  for (const s of sets) {
    if (!s.label) continue;
    ctx.fillStyle = s.color;
    ctx.fillRect(lx, 11, 12, 8);
    ctx.fillStyle = COLORS.text;
    ctx.fillText(s.label, lx + 16, 15);
    lx += ctx.measureText(s.label).width + 32;
  }
}

// --- color maps -------------------------------------------------------------------------

const VIRIDIS = ["#440154", "#482878", "#3e4989", "#31688e", "#26828e", "#1f9e89", "#35b779", "#6ece58", "#b5de2b", "#fde725"];
const DIVERGING = ["#2166ac", "#4393c3", "#92c5de", "#d1e5f0", "#f0f0f0", "#fddbc7", "#f4a582", "#d6604d", "#b2182b"];

function hexRgb(h) { return [1, 3, 5].map((i) => parseInt(h.slice(i, i + 2), 16)); }
const VIR = VIRIDIS.map(hexRgb), DIV = DIVERGING.map(hexRgb);

function ramp(stops, f) {
  const x = Math.min(1, Math.max(0, f)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x));
  const g = x - i;
  const c = stops[i].map((v, j) => Math.round(v + g * (stops[i + 1][j] - v)));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

// {lo, hi, color(v)}: signed channels on a diverging map centered at 0, others sequential.
export function colorScale(values, signed) {
  let lo = Infinity, hi = -Infinity;
  for (const v of values) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
  if (signed) {
    const a = Math.max(Math.abs(lo), Math.abs(hi)) || 1;
    return { lo: -a, hi: a, color: (v) => ramp(DIV, (v + a) / (2 * a)) };
  }
  if (hi - lo < 1e-9) hi = lo + 1;
  return { lo, hi, color: (v) => ramp(VIR, (v - lo) / (hi - lo)) };
}

// Bounds [x0, x1, y0, y1] of several paths, for maps drawn at one scale.
export function bounds(paths) {
  let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
  for (const p of paths) for (let i = 0; i < p.x.length; i++) {
    x0 = Math.min(x0, p.x[i]); x1 = Math.max(x1, p.x[i]); y0 = Math.min(y0, p.y[i]); y1 = Math.max(y1, p.y[i]);
  }
  return Number.isFinite(x0) ? [x0, x1, y0, y1] : [0, 1, 0, 1];
}

// The map's projection: world (x, y) [m] to the canvas's CSS pixels and back; y up, equal aspect.
export function mapView(w, h, [x0, x1, y0, y1], pad = 18) {
  const k = Math.min((w - 2 * pad) / (x1 - x0 || 1), (h - 2 * pad) / (y1 - y0 || 1));
  const ox = (w - k * (x1 - x0)) / 2, oy = (h - k * (y1 - y0)) / 2;
  return {
    w, h, k, pad,
    X: (x) => ox + (x - x0) * k,
    Y: (y) => h - oy - (y - y0) * k,
    toWorld: (px, py) => [x0 + (px - ox) / k, y0 + (h - oy - py) / k],
  };
}

// The driven path colored by a channel; `context` paths (other laps) in light gray beneath.
// Returns the map's projection (mapView), for markers drawn on top (mapOverlay).
export function trackMap(canvas, { path, context = [], scale, box }) {
  const { ctx, w, h } = prepare(canvas);
  const view = mapView(w, h, box || bounds([path, ...context].filter(Boolean)));
  const { X, Y, k, pad } = view;
  ctx.lineCap = "round";
  ctx.strokeStyle = "#cfd6de"; ctx.lineWidth = 1;
  for (const p of context) {
    ctx.beginPath();
    p.x.forEach((x, i) => (i ? ctx.lineTo(X(x), Y(p.y[i])) : ctx.moveTo(X(x), Y(p.y[i]))));
    ctx.stroke();
  }
  if (!path || !path.x.length) {
    ctx.fillStyle = COLORS.axis; ctx.textAlign = "center";
    ctx.fillText("no samples", w / 2, h / 2);
    return view;
  }
  ctx.lineWidth = 4;
  for (let i = 1; i < path.x.length; i++) {
    ctx.strokeStyle = scale.color(path.c[i]);
    ctx.beginPath(); ctx.moveTo(X(path.x[i - 1]), Y(path.y[i - 1])); ctx.lineTo(X(path.x[i]), Y(path.y[i])); ctx.stroke();
  }
  // start/finish marker and a 1 m scale bar
  ctx.fillStyle = COLORS.text;
  ctx.beginPath(); ctx.arc(X(path.x[0]), Y(path.y[0]), 5, 0, 2 * Math.PI); ctx.fill();
  ctx.fillRect(pad, h - pad, k, 2);
  ctx.textAlign = "left"; ctx.textBaseline = "bottom";
  ctx.fillText("1 m", pad, h - pad - 3);
  return view;
}

// A transparent canvas stacked on a map canvas (same CSS box) for markers that move with a
// cursor or a replay: redrawing them leaves the map itself alone. Call place() after the map
// was redrawn or resized; draw(markers): [{x, y, color, ring?, heading?, headingColor?}] in world metres.
export function mapOverlay(base, overlay) {
  let view = null;
  const api = {
    place(v) {
      view = v;
      const ratio = window.devicePixelRatio || 1;
      Object.assign(overlay.style, {
        left: `${base.offsetLeft + base.clientLeft}px`, top: `${base.offsetTop + base.clientTop}px`,
        width: `${base.clientWidth}px`, height: `${base.clientHeight}px`,
      });
      overlay.width = Math.round(base.clientWidth * ratio);
      overlay.height = Math.round(base.clientHeight * ratio);
    },
    // The distance s of `lap` {s, x, y} at its point nearest a mouse event on the map (in
    // pixels, as the user sees it); null before the map was placed or without points.
    nearest(lap, e) {
      if (!view || !lap || !lap.s.length) return null;
      let best = -1, bestD = Infinity;
      for (let i = 0; i < lap.x.length; i++) {
        const d = (view.X(lap.x[i]) - e.offsetX) ** 2 + (view.Y(lap.y[i]) - e.offsetY) ** 2;
        if (d < bestD) { bestD = d; best = i; }
      }
      return best >= 0 ? lap.s[best] : null;
    },
    // paths: [{x, y, color, width}] beneath the markers (e.g. the part of a lap a plot zooms on).
    draw(markers, paths = []) {
      const ratio = window.devicePixelRatio || 1;
      const ctx = overlay.getContext("2d");
      ctx.setTransform(1, 0, 0, 1, 0, 0);
      ctx.clearRect(0, 0, overlay.width, overlay.height);
      if (!view) return;
      ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
      ctx.lineCap = "round"; ctx.lineJoin = "round";
      for (const p of paths) {
        if (p.x.length < 2) continue;
        ctx.strokeStyle = p.color; ctx.lineWidth = p.width || 10;
        ctx.beginPath();
        p.x.forEach((x, i) => (i ? ctx.lineTo(view.X(x), view.Y(p.y[i])) : ctx.moveTo(view.X(x), view.Y(p.y[i]))));
        ctx.stroke();
      }
      for (const m of markers) {
        if (!Number.isFinite(m.x) || !Number.isFinite(m.y)) continue;
        const px = view.X(m.x), py = view.Y(m.y);
        if (Number.isFinite(m.heading)) {
          // heading psi: counter-clockwise from +x, y up (the canvas's y points down)
          ctx.strokeStyle = m.headingColor || m.color; ctx.lineWidth = 3; ctx.lineCap = "round";
          ctx.beginPath(); ctx.moveTo(px, py);
          ctx.lineTo(px + 16 * Math.cos(m.heading), py - 16 * Math.sin(m.heading)); ctx.stroke();
        }
        ctx.beginPath(); ctx.arc(px, py, m.ring ? 8 : 7, 0, 2 * Math.PI);
        ctx.fillStyle = "#ffffff"; ctx.fill();
        ctx.beginPath(); ctx.arc(px, py, m.ring ? 6 : 5, 0, 2 * Math.PI);
        if (m.ring) { ctx.strokeStyle = m.color; ctx.lineWidth = 3; ctx.stroke(); } else { ctx.fillStyle = m.color; ctx.fill(); }
      }
    },
  };
  return api;
}

export function legendBar(canvas, scale, label) {
  const { ctx, w } = prepare(canvas);
  const x0 = 60, x1 = w - 60, y = 6, hh = 14;
  for (let x = x0; x < x1; x++) {
    ctx.fillStyle = scale.color(scale.lo + ((x - x0) / (x1 - x0)) * (scale.hi - scale.lo));
    ctx.fillRect(x, y, 1.5, hh);
  }
  ctx.fillStyle = COLORS.text; ctx.textBaseline = "top";
  ctx.textAlign = "right"; ctx.fillText(scale.lo.toFixed(2), x0 - 6, y);
  ctx.textAlign = "left"; ctx.fillText(scale.hi.toFixed(2), x1 + 6, y);
  ctx.textAlign = "center"; ctx.fillText(label, w / 2, y + hh + 6);
}

// --- heatmap ----------------------------------------------------------------------------

function textOn(color) {
  const [r, g, b] = (color.match(/\d+/g) || [255, 255, 255]).map(Number);
  return 0.299 * r + 0.587 * g + 0.114 * b < 140 ? "#ffffff" : COLORS.text;
}

// Cells colored by value: xs columns and ys rows (their labels), value(i, j) (null: no data);
// `scale` from colorScale, so two maps can share one.
export function heatmap(canvas, { xs, ys, value, scale, xLabel = "", yLabel = "", digits = 3 }) {
  const { ctx, w, h } = prepare(canvas);
  const m = { l: 78, r: 12, t: 10, b: 44 };
  const cw = (w - m.l - m.r) / Math.max(1, xs.length), ch = (h - m.t - m.b) / Math.max(1, ys.length);
  ctx.textAlign = "center"; ctx.textBaseline = "middle";
  for (let i = 0; i < xs.length; i++) {
    for (let j = 0; j < ys.length; j++) {
      const v = value(i, j);
      const x = m.l + i * cw, y = h - m.b - (j + 1) * ch;
      const fill = v === null || !Number.isFinite(v) ? "#e5e9ee" : scale.color(v);
      ctx.fillStyle = fill;
      ctx.fillRect(x + 1, y + 1, cw - 2, ch - 2);
      if (fill !== "#e5e9ee" && cw > 44 && ch > 18) {
        ctx.fillStyle = textOn(fill);
        ctx.fillText(v.toFixed(digits), x + cw / 2, y + ch / 2);
      }
    }
  }
  ctx.fillStyle = COLORS.axis; ctx.textBaseline = "top";
  xs.forEach((t, i) => ctx.fillText(String(t), m.l + (i + 0.5) * cw, h - m.b + 4));
  ctx.textAlign = "right"; ctx.textBaseline = "middle";
  ys.forEach((t, j) => ctx.fillText(String(t), m.l - 6, h - m.b - (j + 0.5) * ch));
  ctx.textAlign = "center"; ctx.textBaseline = "bottom";
  ctx.fillText(xLabel, (m.l + w - m.r) / 2, h - 4);
  ctx.save(); ctx.translate(12, (m.t + h - m.b) / 2); ctx.rotate(-Math.PI / 2); ctx.textBaseline = "middle";
  ctx.fillText(yLabel, 0, 0); ctx.restore();
}
