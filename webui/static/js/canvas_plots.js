// Our own canvas drawing: a canvas sized to its box, axis ticks, the LTR-vs-a_y scatter, a
// legend row, a color scale's legend bar and heatmaps.

import { COLORS } from "./colors.js";

const FONT = "12px system-ui, -apple-system, Segoe UI, Roboto, sans-serif";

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

// A color scale's legend: the ramp from lo to hi with both ends and the channel's label.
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
