// Track maps on a canvas: the projection from world metres to pixels, the driven path colored
// by a channel, and a marker layer stacked on top that redraws without the map.

import { COLORS } from "./colors.js";
import { prepare } from "./canvas_plots.js";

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

