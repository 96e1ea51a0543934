// One study, from GET /api/studies/{id} (polled while it runs): progress, a metric against
// one axis (lines) or two (heatmaps), roll ON vs OFF, and its runs with links to each run and
// to the compare page for any two.
import { CONFIG, abPair, api, badge, el, errorText, metricDigits, num, numCell, rollText, showMsg, when } from "./api.js";
import { heatmap, legendBar } from "./canvas_plots.js";
import { overlayPlot, watchSize } from "./charts.js";
import { COLORS, colorScale } from "./colors.js";
import { POLL_MS, progressView } from "./study_state.js";

const $ = (id) => document.getElementById(id);
const studyId = Number((location.pathname.match(/\/studies\/(\d+)/) || [])[1]);
const TABLE_METRICS = ["mean_lap_time_s", "fastest_lap_s", "peak_lateral_accel_mps2", "mean_abs_ltr", "peak_abs_ltr",
  "lift_offs", "rollovers"];
const MAX_CELLS = 10; // an axis with more distinct values (Monte-Carlo draws) is binned
$("dl-parquet").href = `/api/studies/${studyId}/results.parquet`;
let study = null;
let lastSig = "";
const selected = new Set();

const label = (k) => CONFIG.metric_labels[k] || k.replace(/_/g, " ");
// Counts of events are whole numbers ("0", not "0.000"); a heatmap cell's mean of them keeps two decimals.
const COUNTS = new Set(["lift_offs", "rollovers"]);
const digitsOf = (k) => (COUNTS.has(k) ? 0 : metricDigits(k));
const axisValue = (row, axis) => (axis === "seed" ? row.seed : row[axis]);
const fmt = (v) => (typeof v === "number" ? String(Number(v.toPrecision(4))) : String(v));

function axisText(spec) {
  return Object.entries(spec.axes || {}).map(([path, a]) => (Array.isArray(a)
    ? `${path} ∈ {${a.map(fmt).join(", ")}}` : `${path} ∈ [${fmt(a.low)}, ${fmt(a.high)}] × ${spec.samples} draws`));
}

function renderHead() {
  const s = study.spec || {};
  $("study-title").textContent = `Study ${study.id}: ${study.name}`;
  const st = $("study-status");
  st.textContent = study.status;
  st.className = `badge st-${study.status}`;
  const roll = (s.roll || []).map((r) => (r ? "ON" : "OFF")).join(" / ");
  $("study-meta").textContent = [`track ${s.track && s.track.name}`, `plants ${(s.plants || []).join(", ")}`,
    `roll ${roll}`, `${s.laps} lap(s)`, `seeds ${(s.seeds || []).join(", ")}`, ...axisText(s),
    `created ${when(study.created_at)}`].join(" · ");
  const p = study.progress;
  const view = progressView(study);
  const bar = $("study-progress");
  bar.setAttribute("aria-valuemax", String(p.total));
  bar.setAttribute("aria-valuenow", String(p.done + p.failed));
  $("bar-done").style.width = `${view.done}%`;
  $("bar-failed").style.width = `${view.failed}%`;
  $("progress-text").replaceChildren(
    el("span", { dataset: { key: "progress.done", value: String(p.done) } }, `${p.done} done`), " · ",
    el("span", { dataset: { key: "progress.failed", value: String(p.failed) } }, `${p.failed} failed`), " · ",
    el("span", { dataset: { key: "progress.total", value: String(p.total) } }, `${p.total} runs in all`),
    p.remaining ? ` · ${p.remaining} to go` : "", view.note ? ` · ${view.note}` : "");
  const d = study.driver;
  if (d && d.error) showMsg($("study-msg"), `The study's driver stopped: ${d.error}`, "warn");
  else if (study.status === "incomplete" && !view.poll) {
    showMsg($("study-msg"), "Incomplete: its driver ended before every point had its run. POST the same spec again (or rerun `rollrace study`) to resume.", "warn");
  } else showMsg($("study-msg"), "");
}

function fillSelects() {
  const metric = $("c-metric"), x = $("c-x"), y = $("c-y");
  if (metric.options.length) return;
  metric.replaceChildren(...CONFIG.study_metrics.map((k) => el("option", { value: k }, label(k))));
  metric.value = "mean_abs_ltr";
  const axes = [...study.axes, "seed"];
  x.replaceChildren(...axes.map((a) => el("option", { value: a }, a)));
  y.replaceChildren(el("option", { value: "" }, "none (lines)"), ...axes.map((a) => el("option", { value: a }, a)));
  for (const s of [metric, x, y]) s.addEventListener("change", renderChart);
}

// Distinct values of an axis as cells: each value, or equal-width bins where there are many.
function cells(values) {
  const uniq = [...new Set(values)].sort((a, b) => (a < b ? -1 : a > b ? 1 : 0));
  if (uniq.length <= MAX_CELLS || !uniq.every((v) => typeof v === "number")) {
    return { labels: uniq.map(fmt), index: (v) => uniq.indexOf(v) };
  }
  const lo = uniq[0], hi = uniq[uniq.length - 1], n = 6, step = (hi - lo) / n;
  const labels = Array.from({ length: n }, (_, i) => `${fmt(lo + i * step)}–${fmt(lo + (i + 1) * step)}`);
  return { labels, index: (v) => Math.min(n - 1, Math.floor((v - lo) / step)) };
}

function mean(xs) { return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : null; }

function renderChart() {
  const metric = $("c-metric").value, xa = $("c-x").value, ya = $("c-y").value;
  const rows = study.rows.filter((r) => Number.isFinite(r[metric]) && axisValue(r, xa) !== null && (!ya || axisValue(r, ya) !== null));
  const empty = $("chart-empty");
  empty.hidden = rows.length > 0;
  empty.textContent = "No stored run has this metric yet.";
  $("line-box").hidden = Boolean(ya) || !rows.length;
  $("heat-box").hidden = !ya || !rows.length;
  if (!rows.length) return;
  const rolls = [[true, "roll ON", COLORS.a], [false, "roll OFF", COLORS.b]];
  if (!ya) {
    const numeric = rows.every((r) => typeof axisValue(r, xa) === "number");
    const xs = cells(rows.map((r) => axisValue(r, xa)));
    const curves = rolls.map(([roll, name, color]) => {
      const groups = new Map();
      for (const r of rows.filter((q) => q.roll === roll)) {
        const k = numeric ? axisValue(r, xa) : xs.index(axisValue(r, xa));
        if (!groups.has(k)) groups.set(k, []);
        groups.get(k).push(r[metric]);
      }
      const keys = [...groups.keys()].sort((a, b) => a - b);
      return { x: keys, y: keys.map((k) => mean(groups.get(k))), label: name, color, width: 2 };
    });
    overlayPlot($("study-line"), curves, { xLabel: numeric ? xa : `${xa} (index)`, yLabel: label(metric), height: 280 });
    return;
  }
  const X = cells(rows.map((r) => axisValue(r, xa))), Y = cells(rows.map((r) => axisValue(r, ya)));
  const grids = {};
  for (const [roll] of rolls) {
    const sums = new Map();
    for (const r of rows.filter((q) => q.roll === roll)) {
      const k = `${X.index(axisValue(r, xa))},${Y.index(axisValue(r, ya))}`;
      if (!sums.has(k)) sums.set(k, []);
      sums.get(k).push(r[metric]);
    }
    grids[roll] = (i, j) => (sums.has(`${i},${j}`) ? mean(sums.get(`${i},${j}`)) : null);
  }
  const all = [];
  for (const g of Object.values(grids)) X.labels.forEach((_, i) => Y.labels.forEach((__, j) => { const v = g(i, j); if (v !== null) all.push(v); }));
  const scale = colorScale(all, false);
  const opts = { xs: X.labels, ys: Y.labels, scale, xLabel: xa, yLabel: ya, digits: digitsOf(metric) || 2 };
  heatmap($("heat-on"), { ...opts, value: grids.true });
  heatmap($("heat-off"), { ...opts, value: grids.false });
  legendBar($("heat-legend"), scale, label(metric));
}

// The run with the same point but the other roll: its roll ON / OFF twin.
function twin(r) {
  const same = (q) => q.plant === r.plant && q.seed === r.seed && study.axes.every((a) => q[a] === r[a]);
  return study.rows.find((q) => q.roll !== r.roll && same(q)) || null;
}

function compareTarget() {
  if (selected.size !== 2) return null;
  const chosen = [...selected].map((id) => study.rows.find((r) => r.run_id === id)).filter(Boolean);
  if (chosen.length !== 2) return null;
  const [a, b] = abPair(chosen);
  return { a: a.run_id, b: b.run_id };
}

function updateCompare() {
  const t = compareTarget();
  $("compare-btn").disabled = !t;
  $("compare-hint").textContent = t ? `Compare run ${t.a} (A) with run ${t.b} (B).`
    : `Select exactly two runs to compare them (A = the roll ON one)${selected.size ? `: ${selected.size} selected` : ""}, or follow a row's link to its twin of the other roll.`;
}

function renderTable() {
  const table = $("study-runs");
  table.tHead.replaceChildren(el("tr", {}, el("th", {}), el("th", {}, "Run"), el("th", {}, "Plant"), el("th", {}, "Roll"),
    // an axis's dotted path may break after a dot (it would keep its column wider than its numbers)
    el("th", {}, "Seed"), ...study.axes.map((a) => el("th", { title: a }, a.replaceAll(".", ".\u200b"))), el("th", {}, "Status"),
    ...TABLE_METRICS.map((k) => el("th", {}, label(k))), el("th", {}, "Compare")));
  const ids = new Set(study.rows.map((r) => r.run_id));
  for (const id of [...selected]) if (!ids.has(id)) selected.delete(id);
  table.tBodies[0].replaceChildren(...study.rows.map((r, i) => {
    const other = twin(r);
    const pair = other && (r.roll ? { a: r.run_id, b: other.run_id } : { a: other.run_id, b: r.run_id });
    const box = el("input", { type: "checkbox", class: "pick", "aria-label": `select run ${r.run_id}`, checked: selected.has(r.run_id),
      onchange: (e) => { if (e.target.checked) selected.add(r.run_id); else selected.delete(r.run_id); updateCompare(); } });
    return el("tr", { dataset: { runId: String(r.run_id), status: r.status } },
      el("td", {}, box),
      el("td", {}, el("a", { href: `/runs/${r.run_id}`, class: "run-link" }, `#${r.run_id}`)),
      el("td", {}, r.plant),
      el("td", {}, el("span", { class: r.roll ? "roll-on" : "roll-off" }, rollText(r.roll))),
      el("td", { class: "num" }, String(r.seed)),
      ...study.axes.map((a) => el("td", { class: "num" }, r[a] === null ? "–" : fmt(r[a]))),
      el("td", { title: r.error || "" }, badge(r.status)),
      ...TABLE_METRICS.map((k) => numCell(`rows.${i}.${k}`, r[k], num(r[k], digitsOf(k)))),
      el("td", {}, pair ? el("a", { href: `/compare?a=${pair.a}&b=${pair.b}`, class: "twin-link" },
        `vs ${rollText(other.roll)} #${other.run_id}`) : null));
  }));
  $("runs-empty").hidden = study.rows.length > 0;
  table.classList.toggle("is-empty", study.rows.length === 0);
  updateCompare();
}

async function refresh() {
  try {
    study = await api(`/api/studies/${studyId}`);
    renderHead();
    const sig = JSON.stringify([study.progress, study.rows.map((r) => [r.run_id, r.status])]);
    if (sig !== lastSig) {
      lastSig = sig;
      fillSelects();
      renderChart();
      renderTable();
    }
    document.body.dataset.ready = "true";
    document.body.dataset.status = study.status;
  } catch (err) {
    showMsg($("study-msg"), err.status === 404 ? `No study ${studyId}.` : `Could not load the study: ${errorText(err)}`);
    if (err.status === 404) return;
  }
  if (!study || progressView(study).poll) setTimeout(refresh, POLL_MS);
}

$("compare-btn").addEventListener("click", () => {
  const t = compareTarget();
  if (t) location.href = `/compare?a=${t.a}&b=${t.b}`;
});
watchSize($("study-line"));
refresh();
