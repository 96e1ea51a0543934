// Colours: the run colours and the color maps that turn a channel's values into colours
// (track maps, heatmaps, their legend bars).

import { CONFIG } from "./api.js";

// Run colours, the product's convention (server/reports/colors.py, CONFIG.colors): A / roll ON
// blue, B / roll OFF orange.
export const COLORS = { a: CONFIG.colors.a, b: CONFIG.colors.b, grid: "#d9dee5", axis: "#4a5563", text: "#1f2933" };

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

