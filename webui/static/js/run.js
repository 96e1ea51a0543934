// One run: status (live over the WebSocket while it runs), summary, laps, plots, reports.
import { CONFIG, LIVE, api, el, errorText, metricDigits, num, numCell, rollText, showMsg, when } from "./api.js";
import { legendBar } from "./canvas_plots.js";
import { livePlot, overlayPlot, watchSize } from "./charts.js";
import { COLORS, colorScale } from "./colors.js";
import { compareChoices } from "./compare_choice.js";
import { CHANNELS, RunTrace, lapsText } from "./laps.js";
import { runReplay } from "./replay.js";
import { SYNC, runCursor } from "./run_cursor.js";
import { stageLine } from "./stage.js";
import { bounds, trackMap } from "./track_maps.js";

const $ = (id) => document.getElementById(id);
const runId = Number((location.pathname.match(/\/runs\/(\d+)/) || [])[1]);
// Laps of one run: never the A/B blue and orange, which mean roll ON / roll OFF on every page.
const LAP_PALETTE = ["#2ca02c", "#9467bd", "#d62728", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22", "#393b79", "#637939"];
let run = null;
let trace = null;
let socket = null;
let live = null;
let reloadTimer = null;
let cursor = null; // the linked cursor, map markers and readout (run_cursor.js)
let replay = null; // the finished run's replay (replay.js)
let knownFinal = null; // the live socket's final message, once it came

// A live run's stage with its progress (stage.js); nothing once it has ended.
function renderStage(stage) {
  $("run-stage").hidden = !stage;
  $("run-stage").replaceChildren(...(stage ? [stageLine(stage)] : []));
}

function renderHead() {
  $("run-title").textContent = `Run ${run.id}: ${rollText(run.roll)}, ${run.plant}`;
  const st = $("run-status");
  st.textContent = run.status;
  st.className = `badge st-${run.status}`;
  const parts = [
    `track ${run.track_name || run.track_id}`, `${run.laps_completed}/${run.laps_requested} laps`,
    `v_max ${num(run.v_max, 2)} m/s`, `seed ${run.seed}`, run.realtime ? "real-time clock" : "lockstep clock",
    `created ${when(run.created_at)}`,
  ];
  if (run.finished_at) parts.push(`finished ${when(run.finished_at)}`);
  $("run-meta").textContent = parts.join(" · ");
  $("stop-btn").hidden = !LIVE.includes(run.status);
  if (run.error) showMsg($("run-msg"), `${run.status}: ${run.error}`, run.status === "failed" ? "error" : "warn");
  const info = run.live;
  const liveBox = $("run-live");
  liveBox.hidden = !info;
  if (info) liveBox.textContent = `${info.phase}: ${info.laps_done} laps done, t = ${num(info.sim_time_s, 1)} s simulated`;
  renderStage(info && info.stage);
  for (const a of document.querySelectorAll("#downloads a[data-fmt]")) a.href = `/api/runs/${run.id}/report.${a.dataset.fmt}`;
  $("downloads").hidden = run.laps_completed === 0 && LIVE.includes(run.status);
}

function renderSummary() {
  const s = run.summary || {};
  const keys = CONFIG.metric_keys.filter((k) => k in s);
  const body = $("summary-table").tBodies[0];
  body.replaceChildren(...keys.map((k) => el("tr", {},
    el("th", {}, CONFIG.metric_labels[k] || k), numCell(`summary.${k}`, s[k], num(s[k], metricDigits(k))))));
  const extra = [];
  if ("completed_laps" in s) extra.push(["Completed laps", s.completed_laps, String(s.completed_laps)]);
  if (s.mpc_solve_ms && s.mpc_solve_ms.median !== undefined) extra.push(["MPC solve median / p99 [ms]", s.mpc_solve_ms.median, `${num(s.mpc_solve_ms.median, 2)} / ${num(s.mpc_solve_ms.p99, 2)}`]);
  for (const k of ["lift_offs", "rollovers", "off_tracks", "deadline_misses"]) if (k in s) extra.push([k.replace(/_/g, " "), s[k], String(s[k])]);
  if (s.raceline_lap_time_s !== undefined) extra.push(["Raceline lap time [s]", s.raceline_lap_time_s, num(s.raceline_lap_time_s, 2)]);
  for (const [label, v, text] of extra) body.append(el("tr", {}, el("th", {}, label), el("td", { class: "num" }, text)));
  $("summary-empty").hidden = keys.length + extra.length > 0;
}

function renderLaps(laps) {
  const keys = CONFIG.lap_metric_keys;
  const table = $("laps-table");
  table.tHead.replaceChildren(el("tr", {}, el("th", {}, "Lap"), el("th", {}, "Time [s]"),
    ...keys.map((k) => el("th", {}, CONFIG.metric_labels[k] || k))));
  const fastest = laps.reduce((b, l) => (b === null || l.time_s < b.time_s ? l : b), null);
  table.tBodies[0].replaceChildren(...laps.map((l, i) => el("tr", { class: l === fastest ? "best" : "" },
    el("td", {}, String(l.lap)), numCell(`laps.${i}.time_s`, l.time_s, num(l.time_s, 3)),
    ...keys.map((k) => numCell(`laps.${i}.${k}`, l[k], num(l[k], metricDigits(k)))))));
  $("laps-empty").hidden = laps.length > 0;
}

// At most MAX_OVERLAID laps against distance: the fastest, the slowest and the latest.
const MAX_OVERLAID = 10;
function overlaidLaps() {
  const all = trace ? trace.lapNumbers() : [];
  if (all.length <= MAX_OVERLAID) return all;
  const byTime = [...trace.laps].sort((x, y) => x.time_s - y.time_s);
  const keep = new Set([byTime[0].lap, byTime[byTime.length - 1].lap]);
  for (let i = all.length - 1; keep.size < MAX_OVERLAID; i--) keep.add(all[i]);
  return all.filter((k) => keep.has(k));
}

function renderPlots() {
  const laps = overlaidLaps();
  const total = trace ? trace.laps.length : 0;
  $("plots-note").textContent = laps.length < total
    ? `${laps.length} of ${total} laps: the fastest, the slowest and the latest.` : "";
  const cols = laps.map((k, i) => ({ k, color: LAP_PALETTE[i % LAP_PALETTE.length], cols: trace.lap(k) })).filter((l) => l.cols);
  for (const ch of Object.keys(CHANNELS)) {
    const curves = cols.map(({ k, color, cols: lap }) => ({ x: lap.s, y: lap[ch], label: `lap ${k}`, color }));
    overlayPlot($(`plot-${ch}`), curves, { yLabel: CHANNELS[ch].axis, sync: SYNC, minSpan: CHANNELS[ch].minSpan, digits: CHANNELS[ch].digits });
  }
  const best = trace ? trace.fastestLap() : null;
  cursor.setLaps(cols, best === null ? null : trace.lap(best, []));
  renderMap();
}

function renderMap() {
  const canvas = $("track-map");
  const ch = $("map-channel").value;
  if (!trace || !trace.laps.length) {
    trackMap(canvas, { path: null, scale: null });
    cursor.placeMap(null); // no lap drawn, so no scale for the markers either
    $("map-legend").hidden = true;
    return;
  }
  $("map-legend").hidden = false;
  const best = trace.fastestLap();
  const lap = trace.lap(best, [ch]);
  const others = overlaidLaps().filter((k) => k !== best).map((k) => trace.lap(k, []));
  const scale = colorScale(lap[ch], CHANNELS[ch].signed);
  cursor.placeMap(trackMap(canvas, { path: { x: lap.x, y: lap.y, c: lap[ch] }, context: others, scale, box: bounds([lap, ...others]) }));
  canvas.dataset.channel = ch;
  legendBar($("map-legend"), scale, CHANNELS[ch].label);
  $("map-cap").textContent = `Track map: fastest lap (${best}) colored by ${CHANNELS[ch].label}; other laps in gray; ring: lap ${best} at the cursor`;
}

async function loadCompareChoices() {
  try {
    const others = compareChoices(run, await api(`/api/runs?track_id=${run.track_id}&status=completed`));
    const form = $("compare-with");
    form.hidden = !others.length || run.status !== "completed";
    if (form.hidden) return;
    // The twin first (compare_choice.js), then the other roll, then the same roll.
    $("compare-other").replaceChildren(...others.map((r) => el("option", { value: String(r.id), dataset: { roll: String(r.roll), twin: String(r.twin) } },
      `#${r.id}: ${rollText(r.roll)}, ${r.plant}, ${lapsText(r.laps_completed)}${r.study_id ? `, study ${r.study_id}` : ""}${r.twin ? " (twin)" : ""}`)));
  } catch { /* optional: leave the form hidden */ }
}

async function loadData() {
  const [laps, samples] = await Promise.all([api(`/api/runs/${runId}/laps`), api(`/api/runs/${runId}/samples`)]);
  const length = (run.summary && run.summary.track_length_m) || null;
  trace = new RunTrace(samples, laps, length);
  renderLaps(laps);
  renderPlots();
}

// The identified delivery gains and delays (GET /api/runs/{id}/delivery), finished runs only.
const DELIVERY_INPUTS = [["a_x", "a_x"], ["m_psi", "M_psi"], ["m_theta", "M_theta"]];
async function loadDelivery() {
  const panel = $("delivery-panel");
  let d;
  try { d = await api(`/api/runs/${runId}/delivery`); } catch { panel.hidden = true; return; }
  panel.hidden = false;
  const note = $("delivery-note");
  note.hidden = !d.note;
  note.textContent = d.note || "";
  // An input whose gain this run cannot identify (controller.sysid.delivery.why_not_identifiable)
  // says so in its row, and why under the table: a gain beside the paper's must not pass for a finding.
  const why = [];
  const rows = d.inputs ? DELIVERY_INPUTS.map(([key, label]) => {
    const x = d.inputs[key];
    const ci = (v) => (v ? `${num(v[0], 2)} - ${num(v[1], 2)}` : "-");
    if (x.identifiable === false && x.why_not) why.push(el("li", { "data-input": key }, `${label}: ${x.why_not}`));
    const name = x.identifiable === false ? [label, el("span", { class: "muted small" }, " not identifiable")] : [label];
    return el("tr", { "data-identifiable": String(x.identifiable !== false) }, el("td", {}, ...name),
      numCell(`delivery.${key}.gain`, x.gain, num(x.gain, 2)), el("td", {}, x.gain === null ? "-" : ci(x.gain_ci)),
      numCell(`delivery.${key}.delay_s`, x.delay_s, num(x.delay_s, 2)), el("td", {}, x.gain === null ? "-" : ci(x.delay_ci_s)),
      el("td", { class: "num" }, num(d.paper[key], 2)));
  }) : [];
  $("delivery-table").tBodies[0].replaceChildren(...rows);
  const whyList = $("delivery-why");
  whyList.hidden = !why.length;
  whyList.replaceChildren(...(why.length ? [el("p", {}, "Not identifiable from this run:"), el("ul", {}, ...why)] : []));
}

async function loadAll() {
  try {
    run = await api(`/api/runs/${runId}`);
  } catch (err) {
    showMsg($("run-msg"), err.status === 404 ? `Run ${runId} not found.` : `Could not load run ${runId}: ${errorText(err)}`);
    for (const s of document.querySelectorAll("main > section:not(#run-head)")) s.hidden = true;
    $("downloads").hidden = true;
    return;
  }
  if (knownFinal && LIVE.includes(run.status)) { run.status = knownFinal.status; run.error = knownFinal.error; }
  renderHead();
  renderSummary();
  try {
    await loadData();
  } catch (err) {
    showMsg($("run-msg"), `Could not load the laps and samples: ${errorText(err)}`);
  }
  const isLive = LIVE.includes(run.status);
  replay.load(isLive ? null : trace);
  // The live telemetry panel is for a run that drives: a finished run's page has none, even
  // when the page was opened while it drove.
  $("live-panel").hidden = !isLive;
  if (isLive) connect(); else { live = null; loadCompareChoices(); await loadDelivery(); }
  document.body.dataset.ready = LIVE.includes(run.status) ? "live" : "true";
}

// While a run is live: its telemetry over the WebSocket; laps and samples re-read per lap.
function connect() {
  if (socket) return;
  $("live-panel").hidden = false;
  live = livePlot($("live-plot"), [
    { label: "v [m/s]", color: COLORS.a },
    { label: "LTR [-]", color: COLORS.b, scale: "ltr" },
  ]);
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  socket = new WebSocket(`${proto}//${location.host}/api/live/${runId}`);
  let finished = false;
  socket.onmessage = (ev) => {
    let msg;
    try { msg = JSON.parse(ev.data); } catch { return; }
    if (msg.type === "sample") {
      const s = msg.sample;
      live.push(s.t, [s.v, s.ltr]);
      live.redraw();
      $("run-live").hidden = false;
      $("run-live").textContent = `lap ${msg.lap}: t = ${num(s.t, 1)} s, v = ${num(s.v, 2)} m/s, LTR = ${num(s.ltr, 3)}`;
    } else if (msg.type === "lap") {
      clearTimeout(reloadTimer);
      reloadTimer = setTimeout(async () => {
        try { run = await api(`/api/runs/${runId}`); renderHead(); await loadData(); } catch { /* next lap retries */ }
      }, 150);
    } else if (msg.type === "status") {
      if (run) { run.status = msg.status; if (msg.stage && run.live) run.live.stage = msg.stage; renderHead(); }
      if (msg.stage) renderStage(msg.stage); // the raceline, the MPC built, the out-lap, lap k of n
    } else if (msg.type === "final") {
      finished = true;
      knownFinal = msg; // the live final comes from memory, maybe before the database has it
      socket.close();
    } else if (msg.type === "error") {
      showMsg($("run-msg"), msg.detail || "live telemetry error");
    }
  };
  socket.onclose = () => {
    socket = null;
    // After the final (or a dropped connection): re-read the run; poll if it is still live.
    // loadAll reconnects while the run is still live.
    setTimeout(loadAll, finished ? 0 : 1500);
  };
}

async function stopRun() {
  try {
    await api(`/api/runs/${runId}/stop`, { method: "POST", auth: true });
    showMsg($("run-msg"), "Stop requested.", "ok");
  } catch (err) {
    showMsg($("run-msg"), `Could not stop the run: ${errorText(err)}`);
  }
  loadAll();
}

function init() {
  cursor = runCursor({ map: $("track-map"), overlay: $("map-overlay"), readout: $("readout-table"), where: $("cursor-s"), resetBtn: $("reset-zoom") });
  replay = runReplay({ box: $("replay-box"), scrub: $("replay-scrub"), playBtn: $("replay-play"), speedSel: $("replay-speed"),
    readout: $("replay-readout"), clock: $("replay-clock"), link3d: $("replay-3d"), runId, cursor });
  $("map-channel").replaceChildren(...Object.entries(CHANNELS).map(([k, c]) => el("option", { value: k }, c.label)));
  $("map-channel").value = "ltr";
  $("map-channel").addEventListener("change", renderMap);
  $("stop-btn").addEventListener("click", stopRun);
  $("compare-with").addEventListener("submit", (e) => {
    e.preventDefault();
    const other = Number($("compare-other").value);
    const otherRun = { id: other, roll: $("compare-other").selectedOptions[0].dataset.roll === "true" };
    const a = run.roll || !otherRun.roll ? run.id : other;
    const b = a === run.id ? other : run.id;
    location.href = `/compare?a=${a}&b=${b}`;
  });
  for (const ch of Object.keys(CHANNELS)) watchSize($(`plot-${ch}`));
  window.addEventListener("resize", () => { clearTimeout(window._mapT); window._mapT = setTimeout(renderMap, 150); });
  if (!Number.isInteger(runId)) { showMsg($("run-msg"), "No run id in the address."); return; }
  loadAll();
}

init();
