// Plots: uPlot (vendored, global `uPlot`) for traces against distance or time (linked by a
// sync key: charts_link.js), static or streaming. The canvas drawing is in canvas_plots.js
// (scatter, heatmap) and track_maps.js (maps), the colours in colors.js.

import { COLORS } from "./colors.js";
import { cursorX, linkedPlot, paddedRange, valueAtX } from "./charts_link.js";

// the linked cursor and zoom (charts_link.js), here for the pages that import charts.js
export { linkGroup } from "./charts_link.js";

const plots = new WeakMap(); // container -> uPlot instance

function plotWidth(container) {
  return Math.max(240, Math.floor(container.clientWidth || container.parentElement.clientWidth || 480));
}

// The y axis's label as it fits along the plot: uPlot draws it rotated, centred, and cuts what
// is longer than the plot is high ("Lateral acceleration a_y [m"). A label too long loses its
// words before the unit (the heading above each plot names the channel in full).
const LABEL_FONT = "bold 12px system-ui, -apple-system, \"Segoe UI\", Roboto, sans-serif";
let measureCtx = null;
export function labelWidth(text, font = LABEL_FONT) {
  measureCtx = measureCtx || document.createElement("canvas").getContext("2d");
  measureCtx.font = font;
  return measureCtx.measureText(text).width;
}

export function fitLabel(text, room, font = LABEL_FONT) {
  if (!text || labelWidth(text, font) <= room) return text;
  const words = text.split(" ");
  for (let k = 1; k < words.length; k++) {
    const shorter = words.slice(k).join(" ");
    if (labelWidth(shorter, font) <= room) return shorter;
  }
  return words[words.length - 1];
}

// Curves [{x, y, label, color, dash?}] drawn against a shared x axis (uPlot.join aligns them).
// sync: a linkGroup key (cursor + x zoom shared); minSpan: the y axis's smallest span; digits:
// the decimals of the legend's values, which are each curve's value at the cursor's distance
// (between its samples, as the run page's readout), not the nearest sample's.
export function overlayPlot(container, curves, { xLabel = "distance in lap [m]", yLabel = "", height = 220, xTime = false, sync = null, minSpan = null, digits = 3 } = {}) {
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
      { label: fitLabel(yLabel, height - 50), labelFont: LABEL_FONT, stroke: COLORS.axis, grid: { stroke: COLORS.grid, width: 1 }, size: 56 },
    ],
    series: [
      { label: xLabel, value: (u) => { const x = cursorX(u); return x === null ? "–" : x.toFixed(2); } },
      ...usable.map((c) => ({
        label: c.label, stroke: c.color, width: c.width || 1.5, spanGaps: true, dash: c.dash,
        value: (u, v, si) => {
          const w = valueAtX(u, si, cursorX(u));
          return w === null ? "–" : w.toFixed(digits);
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
