// Colours: the run colours and the color maps that turn a channel's values into colours
// (track maps, heatmaps, their legend bars).

import { CONFIG } from "./api.js";

// Run colours, the product's convention (server/reports/colors.py, CONFIG.colors): A / roll ON
// blue, B / roll OFF orange.
export const COLORS = { a: CONFIG.colors.a, b: CONFIG.colors.b, grid: "#d9dee5", axis: "#4a5563", text: "#1f2933" };

// Many runs or laps on one plot: roll ON in cool hues, roll OFF in warm ones, each family
// led by the product's colour (so one ON and one OFF run are blue and orange as everywhere)
// and its members far apart in CIELAB (every pair of the twelve at least MIN_DELTA_E apart,
// tests/test_compare_n_page.py), rather than shades of one hue (blue and navy read as one).
export const RUN_PALETTE = {
  on: [CONFIG.colors.a, "#00a087", "#7b3fbf", "#5cc8f2", "#263285", "#6f8f00"],
  off: [CONFIG.colors.b, "#c4122f", "#8c5a2b", "#e6b800", "#e0609e", "#5c1a1a"],
  other: ["#555f6b", "#9aa3ad", "#222831"],
};
export const MIN_DELTA_E = 25;

// A picker of run colours in order of use: the n-th run of a roll gets its family's n-th colour.
export function shadePicker() {
  const used = { on: 0, off: 0, other: 0 };
  return (roll) => {
    const g = roll === true ? "on" : roll === false ? "off" : "other";
    const list = RUN_PALETTE[g];
    return list[used[g]++ % list.length];
  };
}

// CIE76 colour difference of two "#rrggbb" colours (sRGB, D65): about 2.3 is just noticeable,
// over 20 reads as another colour.
export function deltaE(h1, h2) {
  const [a, b] = [h1, h2].map(lab);
  return Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

function lab(h) {
  const lin = hexRgb(h).map((c) => { const v = c / 255; return v <= 0.04045 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; });
  const xyz = [
    (0.4124 * lin[0] + 0.3576 * lin[1] + 0.1805 * lin[2]) / 0.95047,
    0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2],
    (0.0193 * lin[0] + 0.1192 * lin[1] + 0.9505 * lin[2]) / 1.08883,
  ].map((t) => (t > 216 / 24389 ? Math.cbrt(t) : (24389 / 27 * t + 16) / 116));
  return [116 * xyz[1] - 16, 500 * (xyz[0] - xyz[1]), 200 * (xyz[1] - xyz[2])];
}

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

