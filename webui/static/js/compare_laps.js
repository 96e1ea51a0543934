// Compare any laps of any runs against one reference lap: everything from GET /api/compare/laps
// (traces of a channel or a channel-math expression and their delta time at equal distance,
// the lap table with sectors and theoretical bests, histograms per run, the tracks' edges).
// The page's state lives in its address (?runs=&laps=&ref=&channel=&hist=&sectors=).
import { api, el, errorText, num, numCell, rollText, showMsg } from "./api.js";
import { linkGroup, overlayPlot, watchSize } from "./charts.js";
import { shadePicker } from "./colors.js";
import { deltaLegend, deltaScale, edgedTrackMap, histogramPlot, outlineBounds } from "./compare_charts.js";
import { bestShown, interp, lapsText } from "./laps.js";
import { mapOverlay } from "./track_maps.js";

const $ = (id) => document.getElementById(id);
const SYNC = "compare-laps"; // the traces and the delta time share one cursor and x zoom
const BEST_COLOR = "#6b3fa0";
// Channels people pick most, in the view's units (roll in degrees); any expression works.
const PRESETS = [
  ["v", "Speed v [m/s]"], ["ltr", "LTR [-]"], ["abs(ltr)", "|LTR| [-]"], ["a_y", "Lateral acceleration a_y [m/s²]", "a_y [m/s²]"],
  ["deg(theta)", "Roll θ [deg]"], ["deg(theta_star)", "Roll target θ* [deg]"], ["deg(psi_dot)", "Yaw rate ψ̇ [deg/s]"],
  ["cte", "Cross-track error [m]"], ["ltr * a_y", "LTR · a_y [m/s²]"], ["v**2 / 9.81", "v² / g [m]"],
];
// The channels of channel math: the server's one list (the answer's `math`), the one its
// errors name; the wheel loads only where the plant measures them.
function renderMathHint(m) {
  if (!m) return;
  const wheels = new Set(m.wheel_channels);
  $("cl-channel-names").textContent = `${m.channels.filter((c) => !wheels.has(c)).join(", ")}; where the plant measures wheel loads, ${m.wheel_channels.join(", ")}`;
  $("cl-functions").textContent = m.functions.join(", ");
}
const labelOf = (expr) => (PRESETS.find(([e]) => e === expr) || [expr, expr])[1];
// the y axis's label: a preset's without its words (the heading above the plot has them all)
const axisOf = (expr) => { const p = PRESETS.find(([e]) => e === expr); return p ? p[2] || p[1] : expr; };

const q = new URLSearchParams(location.search);
const list = (s) => (s || "").split(",").map((x) => x.trim()).filter(Boolean);
const state = {
  runs: list(q.get("runs")).map(Number).filter((x) => Number.isInteger(x) && x > 0),
  picks: list(q.get("laps")),
  ref: q.get("ref") || null,
  channel: q.get("channel") || "v",
  hist: q.get("hist") || "abs(ltr)",
  sectors: Number(q.get("sectors")) || 3,
  best: "picked",
  mapLap: null,
};
let data = null;
let pending = 0;
const link = linkGroup(SYNC);
let layer = null;    // the map's marker layer (track_maps.js mapOverlay)
let mapTrace = null; // the mapped lap on the grid: {s, x, y, dt, label}
const CURSOR_HINT = "Move over a plot or the map: where the mapped lap is at that distance, and its Δt.";

function query() {
  const p = new URLSearchParams();
  if (state.runs.length) p.set("runs", state.runs.join(","));
  if (state.picks.length) p.set("laps", state.picks.join(","));
  if (state.ref) p.set("ref", state.ref);
  p.set("channel", state.channel);
  p.set("hist", state.hist);
  p.set("sectors", String(state.sectors));
  return p.toString();
}

const runLabel = (r) => `run ${r.run_id}`;
const lapLabel = (l) => `run ${l.run_id} lap ${l.lap}`;
const trackText = (r) => `${r.track_name || "track"}${r.track_version ? ` v${r.track_version}` : ""}, ${num(r.length_m, 2)} m`;

// Colors of the picked laps and of the runs (for the histograms): roll ON blues, roll OFF oranges.
function colorsOf(d) {
  const lapShade = shadePicker(), runShade = shadePicker();
  return {
    lap: Object.fromEntries(d.laps.map((l) => [l.key, lapShade(l.roll)])),
    run: Object.fromEntries(d.runs.map((r) => [r.run_id, runShade(r.roll)])),
  };
}

function renderPicker(d) {
  const picked = new Set(d.laps.map((l) => l.key));
  $("cl-picker").replaceChildren(...d.runs.map((r) => {
    const head = el("legend", {},
      el("a", { href: `/runs/${r.run_id}`, class: r.roll === false ? "roll-off" : "roll-on" }, runLabel(r)),
      ` ${rollText(r.roll)}, ${r.plant}, ${trackText(r)} `,
      el("button", { type: "button", class: "link-btn", title: `remove run ${r.run_id}`, dataset: { remove: String(r.run_id) },
        onclick: () => removeRun(r.run_id) }, "×"));
    const boxes = r.laps.length ? r.laps.map((l) => {
      const key = `${r.run_id}:${l.lap}`;
      const box = el("input", { type: "checkbox", value: key, checked: picked.has(key), dataset: { key } });
      box.addEventListener("change", () => togglePick(key, box.checked));
      return el("label", { class: "lap-pick" }, box, ` lap ${l.lap}: ${l.time_s.toFixed(2)} s${l.lap === r.fastest_lap ? " (fastest)" : ""}`);
    }) : [el("span", { class: "muted", dataset: { empty: "true" } }, "completed no lap: nothing to compare")];
    return el("fieldset", { class: "run-pick", dataset: { run: String(r.run_id) } }, head, ...boxes);
  }));
}

function renderTable(d, colors) {
  const n = d.n_sectors;
  $("cl-laps-table").tHead.replaceChildren(el("tr", {},
    el("th", {}, "Ref"), el("th", {}, "Lap"), el("th", {}, "Roll, plant"), el("th", {}, "Track"),
    el("th", {}, "Lap [s]"), el("th", {}, "Δ [s]"),
    ...Array.from({ length: n }, (_, j) => el("th", {}, `S${j + 1} [s]`)),
    el("th", {}, "Mean |LTR|"), el("th", {}, "Peak |LTR|")));
  // green: the best of each sector column, every lap that ties it as shown (laps.js bestShown)
  const bestSec = Array.from({ length: n }, (_, j) => bestShown(d.laps.map((l) => l.sectors_s[j])));
  const rows = d.laps.map((l, i) => {
    const radio = el("input", { type: "radio", name: "ref", value: l.key, checked: l.is_ref, title: "make this the reference lap" });
    radio.addEventListener("change", () => { state.ref = l.key; load(); });
    return el("tr", { class: l.is_ref ? "chosen" : "", dataset: { lap: l.key } },
      el("td", {}, radio),
      el("td", {}, el("span", { class: "swatch", style: `background:${colors.lap[l.key]}` }), ` ${lapLabel(l)}`),
      el("td", { class: "wrap" }, `${rollText(l.roll)}, ${l.plant}`), el("td", { class: "wrap" }, trackText(l)),
      numCell(`laps.${i}.time_s`, l.time_s, l.time_s.toFixed(3)),
      Object.assign(numCell(`laps.${i}.delta_s`, l.delta_s, l.is_ref ? "ref" : `${l.delta_s > 0 ? "+" : ""}${l.delta_s.toFixed(3)}`),
        { className: `num ${l.is_ref ? "" : l.delta_s < 0 ? "gain" : "loss"}` }),
      ...l.sectors_s.map((v, j) => Object.assign(numCell(`laps.${i}.sectors_s.${j}`, v, v.toFixed(3)),
        { className: `num ${bestSec[j](v) ? "best-cell" : ""}` })),
      numCell(`laps.${i}.mean_abs_ltr`, l.mean_abs_ltr, num(l.mean_abs_ltr, 3)),
      numCell(`laps.${i}.peak_abs_ltr`, l.peak_abs_ltr, num(l.peak_abs_ltr, 3)));
  });
  d.best.forEach((b, k) => {
    rows.push(el("tr", { class: "ideal best-row", dataset: { best: b.scope === "picked" ? "picked" : String(b.run_id) } },
      el("td", {}), el("td", { colspan: 3 }, b.label, el("span", { class: "muted small" }, ` (${b.laps_used} laps)`)),
      numCell(`best.${k}.total_s`, b.total_s, b.total_s.toFixed(3)),
      numCell(`best.${k}.delta_s`, b.delta_s, `${b.delta_s > 0 ? "+" : ""}${b.delta_s.toFixed(3)}`),
      ...b.sectors.map((s, j) => el("td", { class: "num", dataset: { key: `best.${k}.sectors.${j}.time_s`, value: String(s.time_s) } },
        s.time_s.toFixed(3), el("div", { class: "src small", dataset: { src: `${s.run_id}:${s.lap}` } }, `run ${s.run_id} lap ${s.lap}`))),
      el("td", {}), el("td", {})));
  });
  $("cl-laps-table").tBodies[0].replaceChildren(...rows);
}

function bestTrace(d) {
  return d.best.find((b) => (state.best === "picked" ? b.scope === "picked" : String(b.run_id) === state.best)) || d.best[0];
}

function renderBestSelect(d) {
  const sel = $("cl-best");
  sel.replaceChildren(...d.best.map((b) => el("option", { value: b.scope === "picked" ? "picked" : String(b.run_id) },
    `${b.scope === "picked" ? "the picked laps" : `run ${b.run_id}`}: ${b.total_s.toFixed(2)} s`)));
  if (![...sel.options].some((o) => o.value === state.best)) state.best = "picked";
  sel.value = state.best;
}

function renderTraces(d, colors) {
  const b = bestTrace(d);
  const curves = (key) => [
    ...d.laps.map((l) => ({ x: d.s_m, y: l[key], label: `${lapLabel(l)}${l.is_ref ? " (ref)" : ""}`, color: colors.lap[l.key], width: l.is_ref ? 2.5 : 1.5 })),
    { x: d.s_m, y: b[key], label: `${b.label} (${b.total_s.toFixed(2)} s)`, color: BEST_COLOR, dash: [6, 4], width: 2 },
  ];
  const xLabel = d.normalised ? "distance along the reference lap [m] (normalised)" : "distance in lap [m]";
  $("cl-value-title").textContent = labelOf(d.channel);
  overlayPlot($("cl-plot-value"), curves("value"), { xLabel, yLabel: axisOf(d.channel), sync: SYNC });
  overlayPlot($("cl-plot-dt"), curves("dt"), { xLabel, yLabel: "Δt to the reference [s]", sync: SYNC });
  Object.assign($("cl-plot-value").dataset, { channel: d.channel, series: String(d.laps.length + 1), best: b.scope === "picked" ? "picked" : String(b.run_id) });
  Object.assign($("cl-plot-dt").dataset, { ref: d.ref.key, series: String(d.laps.length + 1) });
}

function renderMap(d) {
  const sel = $("cl-map-lap");
  const others = d.laps.filter((l) => !l.is_ref);
  const opts = [...others, ...d.laps.filter((l) => l.is_ref)].map((l) => el("option", { value: l.key }, `${lapLabel(l)}${l.is_ref ? " (ref)" : ""}`));
  opts.push(el("option", { value: "best" }, bestTrace(d).label));
  sel.replaceChildren(...opts);
  // The reference against itself is all zeros: a lap that became the reference gives way.
  if (!state.mapLap || state.mapLap === d.ref.key && others.length || ![...sel.options].some((o) => o.value === state.mapLap)) {
    state.mapLap = (others[0] || d.laps[0]).key;
  }
  sel.value = state.mapLap;
  const lap = state.mapLap === "best" ? null : d.laps.find((l) => l.key === state.mapLap);
  const trace = lap || bestTrace(d);
  const refLap = d.laps.find((l) => l.is_ref);
  const outline = d.tracks[String((lap || refLap).track_id)];
  const path = { x: trace.x, y: trace.y, c: trace.dt };
  const scale = deltaScale(trace.dt);
  const view = edgedTrackMap($("cl-map"), { outline, path, scale, box: outlineBounds([outline], [path]) });
  mapTrace = { s: d.s_m, x: trace.x, y: trace.y, dt: trace.dt, label: lap ? lapLabel(lap) : trace.label };
  layer.place(view);
  drawCursor();
  deltaLegend($("cl-map-legend"), scale, `Δt of ${lap ? lapLabel(lap) : trace.label} to ${lapLabel(refLap)} (ref) [s]`);
  Object.assign($("cl-map").dataset, { lap: state.mapLap, dtEnd: String(trace.dt[trace.dt.length - 1]) });
  $("cl-map-cap").textContent = `${outline.name}${outline.version ? ` v${outline.version}` : ""}: both edges, the start line and ` +
    "the direction of travel; the path green where it gains time on the reference, red where it loses.";
}

// The plots' cursor (distance along the reference lap) as a ring on the map, and the mapped
// lap's delta time there; hovering the map moves the plots' cursor to the nearest point.
function drawCursor() {
  const s = link.cursorX;
  const where = $("cl-cursor");
  if (s === null || !mapTrace) {
    layer.draw([]);
    where.textContent = CURSOR_HINT;
    where.dataset.s = "";
    $("cl-map-overlay").dataset.cursor = "";
    return;
  }
  const x = interp(mapTrace.s, mapTrace.x, s), y = interp(mapTrace.s, mapTrace.y, s), dt = interp(mapTrace.s, mapTrace.dt, s);
  layer.draw([{ x, y, color: "#1f2933", ring: true }]);
  where.textContent = `${s.toFixed(2)} m: ${mapTrace.label} ${dt > 0 ? "+" : ""}${dt.toFixed(3)} s to the reference`;
  Object.assign(where.dataset, { s: String(s), dt: String(dt) });
  $("cl-map-overlay").dataset.cursor = `${x},${y}`;
}

function hoverMap(e) {
  const s = layer.nearest(mapTrace, e);
  if (s !== null) link.setCursorX(s);
}

function renderHist(d, colors) {
  const h = d.hist;
  const byId = Object.fromEntries(d.runs.map((r) => [r.run_id, r]));
  const sets = h.runs.filter((r) => r.n > 0).map((r) => ({ share: r.share, color: colors.run[r.run_id],
    label: `run ${r.run_id} (${rollText(byId[r.run_id].roll)})` }));
  histogramPlot($("cl-hist-canvas"), { edges: h.edges, sets, xLabel: labelOf(h.expr) });
  Object.assign($("cl-hist-canvas").dataset, { expr: h.expr, runs: String(sets.length) });
}

function render(d) {
  const colors = colorsOf(d);
  const ref = d.laps.find((l) => l.is_ref);
  $("cl-title").textContent = `Compare laps: ${d.laps.length} laps of ${new Set(d.laps.map((l) => l.run_id)).size} runs`;
  $("cl-sub").textContent = `Reference: ${lapLabel(ref)} (${ref.time_s.toFixed(3)} s); ${d.n_sectors} sectors; ` +
    `distance along the reference lap, ${num(d.ref_length_m, 2)} m.`;
  showMsg($("cl-note"), d.note ? d.note.charAt(0).toUpperCase() + d.note.slice(1) + "." : "", "warn");
  renderPicker(d);
  renderTable(d, colors);
  renderBestSelect(d);
  renderTraces(d, colors);
  renderMap(d);
  renderHist(d, colors);
  renderMathHint(d.math);
}

function writeUrl() {
  history.replaceState(null, "", `${location.pathname}?${query()}`);
}

// One request at a time shown: a slower, older answer never overwrites a newer one.
async function load({ field = null } = {}) {
  const mine = ++pending;
  if (!state.runs.length && !state.picks.length) {
    $("cl-body").hidden = true;
    $("cl-picker").replaceChildren();
    showMsg($("cl-msg"), "Add runs to compare (or open /compare/laps?runs=RUN,RUN).", "info");
    document.body.dataset.ready = "true";
    return;
  }
  let d;
  try {
    d = await api(`/api/compare/laps?${query()}`);
  } catch (err) {
    if (mine !== pending) return;
    const text = errorText(err);
    // A bad expression is the field's message; what was drawn stays, with the last good one.
    const which = /^channel '/.test(text) ? "channel" : /^hist '/.test(text) ? "hist" : field;
    if (err.status === 422 && which && data) {
      showMsg($(`cl-${which}-msg`), text);
      if (which === "channel") state.channel = data.channel; else state.hist = data.hist.expr;
      writeUrl();
      document.body.dataset.ready = "true";
      return;
    }
    showMsg($("cl-msg"), `Cannot compare these laps: ${text}`);
    $("cl-body").hidden = !data;
    document.body.dataset.ready = "true";
    return;
  }
  if (mine !== pending) return;
  data = d;
  state.picks = d.laps.map((l) => l.key);
  state.runs = d.runs.map((r) => r.run_id);
  state.channel = d.channel;
  state.hist = d.hist.expr;
  $("cl-channel").value = d.channel;
  $("cl-hist").value = d.hist.expr;
  writeUrl();
  showMsg($("cl-msg"), "");
  showMsg($("cl-channel-msg"), "");
  showMsg($("cl-hist-msg"), "");
  $("cl-body").hidden = false;
  render(d);
  document.body.dataset.ready = "true";
}

function togglePick(key, on) {
  state.picks = on ? [...state.picks.filter((k) => k !== key), key] : state.picks.filter((k) => k !== key);
  if (!on && state.ref === key) state.ref = null;
  if (!state.picks.length) {
    // nothing picked: the API's default, the fastest lap of each run
    state.ref = null;
  }
  load();
}

function removeRun(id) {
  state.runs = state.runs.filter((r) => r !== id);
  state.picks = state.picks.filter((k) => Number(k.split(":")[0]) !== id);
  if (state.ref && Number(state.ref.split(":")[0]) === id) state.ref = null;
  load();
}

async function fillRunChoices() {
  try {
    const runs = await api("/api/runs?limit=200");
    const done = runs.filter((r) => (r.laps_completed || 0) > 0);
    $("cl-add-run").replaceChildren(el("option", { value: "" }, done.length ? "(finished runs)" : "(no run with a lap yet)"),
      ...done.map((r) => el("option", { value: String(r.id) },
        `run ${r.id}: ${rollText(r.roll)}, ${r.plant}, ${r.track_name || `track ${r.track_id}`}, ${lapsText(r.laps_completed)}`)));
  } catch (err) {
    showMsg($("cl-msg"), `Cannot list the runs: ${errorText(err)}`);
  }
}

function addRuns(ev) {
  ev.preventDefault();
  const typed = list($("cl-run-ids").value.replace(/\s+/g, ","));
  const bad = typed.filter((x) => !/^\d+$/.test(x) || Number(x) < 1);
  if (bad.length) {
    showMsg($("cl-msg"), `Not a run id: ${bad.join(", ")}`);
    return;
  }
  const ids = [...typed.map(Number), ...($("cl-add-run").value ? [Number($("cl-add-run").value)] : [])];
  for (const id of ids) if (!state.runs.includes(id)) state.runs.push(id);
  $("cl-run-ids").value = "";
  $("cl-add-run").value = "";
  // A new run comes with its fastest lap picked.
  const known = new Set(state.picks.map((k) => Number(k.split(":")[0])));
  const fresh = ids.filter((id) => !known.has(id));
  if (state.picks.length && fresh.length) addFastestOf(fresh);
  else load();
}

async function addFastestOf(ids) {
  for (const id of ids) {
    try {
      const laps = await api(`/api/runs/${id}/laps`);
      if (laps.length) state.picks.push(`${id}:${laps.reduce((a, b) => (b.time_s < a.time_s ? b : a)).lap}`);
    } catch { /* an unknown run: the comparison names it */ }
  }
  load();
}

function init() {
  $("cl-channel-list").replaceChildren(...PRESETS.map(([e, l]) => el("option", { value: e }, l)));
  $("cl-channel").value = state.channel;
  $("cl-hist").value = state.hist;
  $("cl-sectors").value = String(state.sectors);
  $("cl-runs-form").addEventListener("submit", addRuns);
  $("cl-channel-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    state.channel = $("cl-channel").value.trim() || "v";
    load({ field: "channel" });
  });
  $("cl-hist-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    state.hist = $("cl-hist").value.trim() || "abs(ltr)";
    load({ field: "hist" });
  });
  $("cl-sectors").addEventListener("change", () => { state.sectors = Number($("cl-sectors").value); load(); });
  $("cl-best").addEventListener("change", () => { state.best = $("cl-best").value; if (data) { const c = colorsOf(data); renderTraces(data, c); renderMap(data); } });
  $("cl-map-lap").addEventListener("change", () => { state.mapLap = $("cl-map-lap").value; if (data) renderMap(data); });
  for (const id of ["cl-plot-value", "cl-plot-dt"]) watchSize($(id));
  layer = mapOverlay($("cl-map"), $("cl-map-overlay"));
  link.onCursor(drawCursor);
  $("cl-map").addEventListener("mousemove", hoverMap);
  $("cl-map").addEventListener("mouseleave", () => link.setCursorX(null));
  let t = null;
  window.addEventListener("resize", () => {
    clearTimeout(t);
    t = setTimeout(() => { if (data) { renderMap(data); renderHist(data, colorsOf(data)); } }, 150);
  });
  fillRunChoices();
  load();
}

init();
