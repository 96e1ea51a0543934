// Compare A (candidate, roll ON) with B (baseline, roll OFF): everything from /api/compare
// and /api/runs/{id}[/laps|/samples]: the paper's table, LTR at matched a_y, laps overlaid,
// delta time, track maps (with the track's edges and direction) and sector times; both LTRs by
// kind (formula and contact) side by side; the runs' events. Tables put B (the baseline) first.
import { CONFIG, RUN_REPORTS, api, el, errorText, metricDigits, num, numCell, pct, rollText, showMsg } from "./api.js";
import { legendBar, scatterPlot } from "./canvas_plots.js";
import { linkGroup, overlayPlot, watchSize } from "./charts.js";
import { COLORS, colorScale } from "./colors.js";
import { edgedTrackMap, outlineBounds } from "./compare_charts.js";
import { deltaClass } from "./deltas.js";
import { CHANNELS, RunTrace, bestShown, completedSamples, deltaTime, interp } from "./laps.js";
import { mapOverlay } from "./track_maps.js";

const $ = (id) => document.getElementById(id);
const q = new URLSearchParams(location.search);
const ids = { a: Number(q.get("a")), b: Number(q.get("b")) };
let cmp = null;
const runs = {};   // side -> run
const traces = {}; // side -> RunTrace

const side = (s) => (s === "a" ? "A" : "B");
const SYNC = "compare-ab"; // the overlays and the delta time: one cursor, one x zoom
const link = linkGroup(SYNC);
const layers = {};   // side -> the map's marker layer
const mapLaps = {};  // side -> the mapped lap's {s, x, y}
const rollHead = (roll) => (roll === true ? "Roll ON" : roll === false ? "Roll OFF" : "Run");

function renderHead() {
  const ra = runs.a, rb = runs.b;
  $("cmp-title").replaceChildren(
    el("a", { href: `/runs/${ra.id}`, class: "side-a" }, `A: run ${ra.id}`), ` (${rollText(ra.roll)}, ${ra.plant}) vs `,
    el("a", { href: `/runs/${rb.id}`, class: "side-b" }, `B: run ${rb.id}`), ` (${rollText(rb.roll)}, ${rb.plant})`);
  $("cmp-sub").textContent = `${ra.track_name || `track ${ra.track_id}`}, ${num(cmp.a.track_length_m, 3)} m · ` +
    `A ${cmp.a.completed_laps} laps, B ${cmp.b.completed_laps} laps completed`;
  const qs = `a=${ids.a}&b=${ids.b}`;
  $("dl-cmp-html").href = `/api/compare/report.html?${qs}`;
  $("dl-cmp-pdf").href = `/api/compare/report.pdf?${qs}`;
  $("cmp-laps-link").href = `/compare/laps?runs=${ids.b},${ids.a}`;
  $("run-downloads").replaceChildren(...["a", "b"].map((s) => el("div", { class: "downloads" },
    el("span", {}, `Run ${runs[s].id} (${side(s)}):`),
    ...RUN_REPORTS.map(([fmt, label]) => el("a", { href: `/api/runs/${runs[s].id}/report.${fmt}`, download: "", dataset: { side: s, fmt } }, label)))));
}

function renderResults() {
  $("col-a").textContent = `${rollHead(cmp.a.roll)} (A)`;
  $("col-b").textContent = `${rollHead(cmp.b.roll)} (B)`;
  const rows = Object.entries(cmp.metrics).map(([key, m]) => {
    const d = metricDigits(key);
    const better = deltaClass(key, m.delta_pct);
    return el("tr", { dataset: { metric: key } },
      el("th", {}, CONFIG.metric_labels[key] || key),
      numCell(`metrics.${key}.b`, m.b, num(m.b, d)),
      numCell(`metrics.${key}.a`, m.a, num(m.a, d)),
      Object.assign(numCell(`metrics.${key}.delta_pct`, m.delta_pct, pct(m.delta_pct)), { className: `num ${better}` }));
  });
  rows.push(el("tr", {}, el("th", {}, "Completed laps"),
    numCell("b.completed_laps", cmp.b.completed_laps, String(cmp.b.completed_laps)),
    numCell("a.completed_laps", cmp.a.completed_laps, String(cmp.a.completed_laps)), el("td", {})));
  $("results-table").tBodies[0].replaceChildren(...rows);
}

// Off-track events, deadline misses... of each run's summary: B, A, and A - B.
function renderEvents() {
  $("ev-col-a").textContent = `${rollHead(cmp.a.roll)} (A)`;
  $("ev-col-b").textContent = `${rollHead(cmp.b.roll)} (B)`;
  $("events-table").tBodies[0].replaceChildren(...Object.entries(cmp.events || {}).map(([key, e]) => {
    const d = e.a === null || e.b === null ? null : e.a - e.b;
    return el("tr", { dataset: { event: key } }, el("th", {}, e.label),
      numCell(`events.${key}.b`, e.b, e.b === null ? "–" : String(e.b)),
      numCell(`events.${key}.a`, e.a, e.a === null ? "–" : String(e.a)),
      el("td", { class: `num ${deltaClass(key, d, 0)}` }, d === null ? "–" : `${d > 0 ? "+" : ""}${d}`));
  }));
}

function renderBins() {
  const bins = cmp.ltr_bins;
  // B (baseline) before A, as every A/B table; an unstable bin (B's |LTR| near zero, so its
  // reduction is noise over a small denominator) is shown greyed and not counted.
  $("bins-table").tBodies[0].replaceChildren(...bins.map((b, i) => el("tr", { class: b.unstable ? "unstable" : "", dataset: { bin: String(i), unstable: String(!!b.unstable) } },
    el("td", {}, `${b.ay_lo.toFixed(2)}–${b.ay_hi.toFixed(2)}`),
    numCell(`ltr_bins.${i}.n_b`, b.n_b, String(b.n_b)),
    numCell(`ltr_bins.${i}.n_a`, b.n_a, String(b.n_a)),
    numCell(`ltr_bins.${i}.ltr_b`, b.ltr_b, num(b.ltr_b, 3)),
    numCell(`ltr_bins.${i}.ltr_a`, b.ltr_a, num(b.ltr_a, 3)),
    Object.assign(numCell(`ltr_bins.${i}.reduction_pct`, b.reduction_pct, b.reduction_pct === null ? "–" : `${b.reduction_pct.toFixed(1)}%`),
      { className: `num reduction ${b.unstable ? "" : deltaClass("reduction", b.reduction_pct)}` }),
    el("td", { class: "bin-status" }, b.unstable ? `no: unstable, ${b.unstable_reason}` : "yes"))));
  $("bins-empty").hidden = bins.length > 0;
  const best = cmp.ltr_headline_pct;
  $("bins-best").replaceChildren(`Headline: the largest mean |LTR| reduction over the stable |a_y| bins (${headlineKind()}): `,
    el("strong", { dataset: { key: "ltr_headline_pct", value: best === null ? "null" : String(best) } }, best === null ? "–" : `${best.toFixed(1)}%`),
    ` (bins of ${cmp.ltr_bin_width} m/s²)`);
  $("bins-note").textContent = cmp.ltr_headline_note || "";

  const pts = {};
  for (const s of ["a", "b"]) {
    const c = completedSamples(traces[s].samples, traces[s].laps, ["a_y", "ltr"]);
    pts[s] = { x: c.a_y.map(Math.abs), y: c.ltr.map(Math.abs) };
  }
  const centers = bins.map((b) => (b.ay_lo + b.ay_hi) / 2);
  scatterPlot($("scatter"), {
    sets: [
      { ...pts.b, color: COLORS.b, label: `B: ${rollText(cmp.b.roll)}` },
      { ...pts.a, color: COLORS.a, label: `A: ${rollText(cmp.a.roll)}` },
    ],
    lines: [
      { x: centers, y: bins.map((b) => b.ltr_b), color: COLORS.b, label: "B binned mean" },
      { x: centers, y: bins.map((b) => b.ltr_a), color: COLORS.a, label: "A binned mean" },
    ],
    xLabel: "|a_y| [m/s²]", yLabel: "|LTR| [-]",
  });
}

// The headline |LTR| numbers are the telemetry's `ltr` column: contact where a run has wheel
// loads, the formula elsewhere (the API's ltr_kind says which; "mixed" when the runs differ).
function headlineKind() {
  return cmp.ltr_kind === "mixed" ? `mixed: A ${cmp.a.ltr_kind}, B ${cmp.b.ltr_kind}` : `${cmp.ltr_kind} LTR`;
}

// Where one run's plant has the kind and the other's not, say whose lacks it.
function missingText(kind) {
  const lacking = ["a", "b"].filter((s) => cmp[s].ltr_kind !== kind);
  return lacking.length === 1 ? `not measured by ${side(lacking[0])}'s plant (${cmp[lacking[0]].plant})` : "not measured by this plant";
}

// A Delta % cell, coloured by the one rule of deltas.js.
function deltaCell(dataKey, metric, v) {
  return Object.assign(numCell(dataKey, v, pct(v)), { className: `num ${deltaClass(metric, v)}` });
}

function renderKinds() {
  const kinds = cmp.ltr_kinds || {};
  $("kinds-table").tBodies[0].replaceChildren(...["formula", "contact"].map((kind) => {
    const r = kinds[kind];
    const name = el("th", {}, kind, cmp.ltr_kind === kind ? el("span", { class: "muted small" }, " (headline)") : null);
    if (!r) return el("tr", { class: "missing", dataset: { kind } }, name, el("td", { colspan: 7, class: "muted" }, missingText(kind)));
    const k = `ltr_kinds.${kind}`;
    const cut = r.ltr_reduction_max_pct;
    return el("tr", { dataset: { kind } }, name,
      numCell(`${k}.mean_abs_ltr.b`, r.mean_abs_ltr.b, num(r.mean_abs_ltr.b, 3)),
      numCell(`${k}.mean_abs_ltr.a`, r.mean_abs_ltr.a, num(r.mean_abs_ltr.a, 3)),
      deltaCell(`${k}.mean_abs_ltr.delta_pct`, "mean_abs_ltr", r.mean_abs_ltr.delta_pct),
      numCell(`${k}.peak_abs_ltr.b`, r.peak_abs_ltr.b, num(r.peak_abs_ltr.b, 3)),
      numCell(`${k}.peak_abs_ltr.a`, r.peak_abs_ltr.a, num(r.peak_abs_ltr.a, 3)),
      deltaCell(`${k}.peak_abs_ltr.delta_pct`, "peak_abs_ltr", r.peak_abs_ltr.delta_pct),
      Object.assign(numCell(`${k}.ltr_reduction_max_pct`, cut, cut === null ? "–" : `${cut.toFixed(1)}%`),
        { className: `num ${deltaClass("reduction", cut)}` }));
  }));
  $("ltr-kind-note").textContent = cmp.ltr_kind === "mixed"
    ? `The |LTR| rows and the matched |a_y| bins mix kinds: A's is the ${cmp.a.ltr_kind} LTR, B's the ${cmp.b.ltr_kind} LTR (not like for like; the formula row of "LTR by kind" is).`
    : `The |LTR| rows and the matched |a_y| bins are the ${cmp.ltr_kind} LTR.`;
  $("ltr-kind-note").dataset.kind = cmp.ltr_kind;
  $("bins-kind").textContent = `(${headlineKind()})`;
}

function lapOptions(select, trace) {
  const fastest = trace.fastestLap();
  select.replaceChildren(...trace.laps.map((l) => el("option", { value: String(l.lap) },
    `lap ${l.lap}: ${l.time_s.toFixed(2)} s${l.lap === fastest ? " (fastest)" : ""}`)));
  if (fastest !== null) select.value = String(fastest);
  select.disabled = !trace.laps.length;
}

const chosenLap = (s) => Number($(`lap-${s}`).value);

function renderOverlays() {
  const la = traces.a.lap(chosenLap("a")), lb = traces.b.lap(chosenLap("b"));
  for (const ch of Object.keys(CHANNELS)) {
    const curves = [];
    if (lb) curves.push({ x: lb.s, y: lb[ch], label: `B lap ${chosenLap("b")}`, color: COLORS.b });
    if (la) curves.push({ x: la.s, y: la[ch], label: `A lap ${chosenLap("a")}`, color: COLORS.a });
    overlayPlot($(`plot-${ch}`), curves, { yLabel: CHANNELS[ch].axis, sync: SYNC, minSpan: CHANNELS[ch].minSpan, digits: CHANNELS[ch].digits });
    $(`plot-${ch}`).previousElementSibling.textContent = CHANNELS[ch].label;
  }
  const d = la && lb ? deltaTime(traces.a, chosenLap("a"), traces.b, chosenLap("b")) : { s: [], dt: [] };
  // The trace's last value (the lap-time difference) for readers and tests.
  $("plot-dt").dataset.end = d.dt.length ? String(d.dt[d.dt.length - 1]) : "";
  overlayPlot($("plot-dt"), [{ x: d.s, y: d.dt, label: `A lap ${chosenLap("a")} - B lap ${chosenLap("b")} [s]`, color: "#6b3fa0", width: 2 }],
    { yLabel: "Δt [s] (> 0: A behind)", sync: SYNC });
}

function renderMaps() {
  const ch = $("map-channel").value;
  const la = traces.a.lap(chosenLap("a"), [ch]), lb = traces.b.lap(chosenLap("b"), [ch]);
  const values = [...(la ? la[ch] : []), ...(lb ? lb[ch] : [])];
  const scale = colorScale(values, CHANNELS[ch].signed);
  const outlines = cmp.track_outline || {};
  const box = outlineBounds([outlines.a, outlines.b], [la, lb].filter(Boolean));
  for (const [s, lap] of [["a", la], ["b", lb]]) {
    const canvas = $(`map-${s}`);
    const view = edgedTrackMap(canvas, { outline: outlines[s], path: lap && { x: lap.x, y: lap.y, c: lap[ch] }, scale, box });
    mapLaps[s] = lap;
    layers[s].place(view);
    canvas.dataset.channel = ch;
    $(`map-${s}-cap`).textContent = `${side(s)}: run ${runs[s].id}, ${rollText(runs[s].roll)}, lap ${chosenLap(s)}`;
  }
  legendBar($("map-legend"), scale, CHANNELS[ch].label);
  drawCursor();
  $("map-legend").dataset.channel = ch;
}

// Where each mapped lap is at the plots' cursor distance: a ring on its map's marker layer.
function drawCursor() {
  const d = link.cursorX;
  for (const s of ["a", "b"]) {
    const lap = mapLaps[s];
    const ok = d !== null && lap && lap.s.length;
    const m = ok ? { x: interp(lap.s, lap.x, d), y: interp(lap.s, lap.y, d), color: COLORS[s], ring: true } : null;
    layers[s].draw(m ? [m] : []);
    $(`map-${s}-overlay`).dataset.cursor = m ? `${m.x},${m.y}` : "";
  }
}

// Hovering a map: the plots' cursor to the nearest point of that map's lap.
function hoverMap(s, e) {
  const d = layers[s].nearest(mapLaps[s], e);
  if (d !== null) link.setCursorX(d);
}

function renderSectors() {
  const n = Number($("n-sectors").value);
  const table = $("sectors-table");
  table.tHead.replaceChildren(el("tr", {}, el("th", {}, "Run"), el("th", {}, "Lap"),
    ...Array.from({ length: n }, (_, j) => el("th", {}, `S${j + 1} [s]`)), el("th", {}, "Lap [s]")));
  const rows = [];
  for (const s of ["b", "a"]) {
    const t = traces[s];
    const table_ = t.laps.map((l) => ({ lap: l.lap, time: l.time_s, sec: t.sectors(l.lap, n) })).filter((r) => r.sec);
    if (!table_.length) continue;
    const best = Array.from({ length: n }, (_, j) => Math.min(...table_.map((r) => r.sec[j])));
    // green: the best of each column, every lap that ties it as shown (laps.js bestShown)
    const isBest = Array.from({ length: n }, (_, j) => bestShown(table_.map((r) => r.sec[j])));
    const isBestLap = bestShown(table_.map((r) => r.time));
    for (const r of table_) {
      rows.push(el("tr", { class: `side-${s}-row ${r.lap === chosenLap(s) ? "chosen" : ""}`, dataset: { side: s, lap: String(r.lap) } },
        el("td", { class: `side-${s}` }, `${side(s)} (run ${runs[s].id})`), el("td", {}, String(r.lap)),
        ...r.sec.map((v, j) => el("td", { class: `num ${isBest[j](v) ? "best-cell" : ""}` }, v.toFixed(3))),
        el("td", { class: `num ${isBestLap(r.time) ? "best-cell" : ""}` }, r.time.toFixed(3))));
    }
    rows.push(el("tr", { class: "ideal" }, el("td", {}, `${side(s)} best sectors`), el("td", {}, ""),
      ...best.map((v) => el("td", { class: "num" }, v.toFixed(3))),
      el("td", { class: "num" }, best.reduce((x, y) => x + y, 0).toFixed(3))));
  }
  table.tBodies[0].replaceChildren(...rows);
}

async function load() {
  if (!Number.isInteger(ids.a) || !Number.isInteger(ids.b) || ids.a <= 0 || ids.b <= 0) {
    showMsg($("cmp-msg"), "Choose two runs to compare on the Runs page (the address needs ?a=RUN&b=RUN).", "info");
    $("cmp-downloads").hidden = true;
    return;
  }
  if (ids.a === ids.b) showMsg($("cmp-msg"), "A and B are the same run.", "warn");
  try {
    // The comparison first: an unknown run or an impossible comparison fails once, readably.
    const c = await api(`/api/compare?a=${ids.a}&b=${ids.b}`);
    const [ra, rb, lapsA, lapsB, sa, sb] = await Promise.all([
      api(`/api/runs/${ids.a}`), api(`/api/runs/${ids.b}`),
      api(`/api/runs/${ids.a}/laps`), api(`/api/runs/${ids.b}/laps`),
      api(`/api/runs/${ids.a}/samples`), api(`/api/runs/${ids.b}/samples`),
    ]);
    cmp = c;
    runs.a = ra; runs.b = rb;
    traces.a = new RunTrace(sa, lapsA, c.a.track_length_m);
    traces.b = new RunTrace(sb, lapsB, c.b.track_length_m);
  } catch (err) {
    showMsg($("cmp-msg"), `Cannot compare run ${ids.a} with run ${ids.b}: ${errorText(err)}`);
    $("cmp-downloads").hidden = true;
    return;
  }
  renderHead();
  if (cmp.nothing_to_compare) {
    // No lap times, no metrics over laps: the table would be the whole run's samples and its
    // deltas would read as results. Say so instead.
    showMsg($("cmp-msg"), `Nothing to compare: ${cmp.nothing_to_compare}.`.replace(": nothing to compare", ""), "warn");
    $("cmp-downloads").hidden = true;
    document.body.dataset.ready = "true";
    return;
  }
  $("cmp-body").hidden = false;
  renderResults();
  renderEvents();
  lapOptions($("lap-a"), traces.a);
  lapOptions($("lap-b"), traces.b);
  renderBins();
  renderKinds();
  renderOverlays();
  renderMaps();
  renderSectors();
  document.body.dataset.ready = "true";
}

function init() {
  $("map-channel").replaceChildren(...Object.entries(CHANNELS).map(([k, c]) => el("option", { value: k }, c.label)));
  $("map-channel").value = "ltr";
  $("map-channel").addEventListener("change", renderMaps);
  for (const s of ["a", "b"]) $(`lap-${s}`).addEventListener("change", () => { renderOverlays(); renderMaps(); renderSectors(); });
  $("n-sectors").addEventListener("change", renderSectors);
  for (const id of ["plot-v", "plot-ltr", "plot-theta", "plot-a_y", "plot-dt"]) watchSize($(id));
  for (const s of ["a", "b"]) {
    layers[s] = mapOverlay($(`map-${s}`), $(`map-${s}-overlay`));
    $(`map-${s}`).addEventListener("mousemove", (e) => hoverMap(s, e));
    $(`map-${s}`).addEventListener("mouseleave", () => link.setCursorX(null));
  }
  link.onCursor(drawCursor);
  let t = null;
  window.addEventListener("resize", () => {
    clearTimeout(t);
    t = setTimeout(() => { if (cmp) { renderMaps(); renderBins(); } }, 150);
  });
  load();
}

init();
