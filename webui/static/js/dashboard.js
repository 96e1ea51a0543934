// Dashboard: start / stop / e-stop panel and the runs table (filters, select two, compare).
import { CONFIG, LIVE, api, badge, el, errorText, getToken, num, rollText, setToken, showMsg, when } from "./api.js";

const $ = (id) => document.getElementById(id);
const selected = new Set(); // run ids in the order they were ticked
let runs = [];
let lastSignature = "";
let timer = null;
let loading = false;

function filterParams() {
  const q = new URLSearchParams();
  if ($("flt-track").value) q.set("track_id", $("flt-track").value);
  if ($("flt-plant").value) q.set("plant", $("flt-plant").value);
  if ($("flt-roll").value) q.set("roll", $("flt-roll").value);
  if ($("flt-status").value) q.set("status", $("flt-status").value);
  return q;
}

function restoreFilters() {
  const q = new URLSearchParams(location.search);
  for (const [id, key] of [["flt-track", "track_id"], ["flt-plant", "plant"], ["flt-roll", "roll"], ["flt-status", "status"]]) {
    if (q.has(key)) $(id).value = q.get(key);
  }
}

function tokenState() {
  const has = Boolean(getToken());
  $("token-state").textContent = has ? "token saved in this browser" : "no token saved: starting and stopping runs needs it";
  $("token-state").className = has ? "ok-text" : "muted";
  $("token").placeholder = has ? "•••••••• (saved)" : "needed to start and stop runs";
}

async function loadTracks() {
  try {
    const tracks = await api("/api/tracks");
    const sel = $("f-track");
    sel.replaceChildren(...tracks.map((t) => el("option", { value: String(t.id) }, t.name)));
    const flt = $("flt-track");
    const keep = flt.value;
    flt.replaceChildren(el("option", { value: "" }, "any"), ...tracks.map((t) => el("option", { value: String(t.id) }, t.name)));
    flt.value = keep;
    if (!tracks.length) showMsg($("control-msg"), "No tracks yet: add one with POST /api/tracks.", "info");
  } catch (err) {
    showMsg($("control-msg"), `Could not load the tracks: ${errorText(err)}`);
  }
}

function compareTarget() {
  if (selected.size !== 2) return null;
  const chosen = [...selected].map((id) => runs.find((r) => r.id === id)).filter(Boolean);
  if (chosen.length !== 2) return null;
  const on = chosen.filter((r) => r.roll === true);
  const a = on.length === 1 ? on[0] : chosen[0];
  const b = chosen.find((r) => r !== a);
  return { a: a.id, b: b.id };
}

function updateCompareButton() {
  const target = compareTarget();
  const btn = $("compare-btn");
  btn.disabled = !target;
  $("compare-hint").textContent = target
    ? `Compare run ${target.a} (A) with run ${target.b} (B).`
    : `Select exactly two runs to compare them (A = the roll ON one)${selected.size ? `: ${selected.size} selected` : ""}.`;
}

function row(r) {
  const live = LIVE.includes(r.status);
  const box = el("input", {
    type: "checkbox", class: "pick", "aria-label": `select run ${r.id}`, checked: selected.has(r.id),
    onchange: (e) => {
      if (e.target.checked) selected.add(r.id); else selected.delete(r.id);
      e.target.closest("tr").classList.toggle("picked", e.target.checked);
      updateCompareButton();
    },
  });
  const summary = r.summary || {};
  const stop = live
    ? el("button", { type: "button", class: "small danger-outline", onclick: () => stopRun(r.id) }, "Stop")
    : null;
  return el("tr", { dataset: { runId: String(r.id), status: r.status }, class: selected.has(r.id) ? "picked" : "" },
    el("td", {}, box),
    el("td", {}, el("a", { href: `/runs/${r.id}` }, `#${r.id}`)),
    el("td", {}, r.track_name || `track ${r.track_id}`),
    el("td", {}, r.plant),
    el("td", {}, el("span", { class: r.roll ? "roll-on" : "roll-off" }, rollText(r.roll))),
    el("td", { class: "status-cell", title: r.error || "" }, badge(r.status), r.error ? el("span", { class: "err-note" }, " ⚠") : null),
    el("td", { class: "num" }, `${r.laps_completed}/${r.laps_requested}`),
    el("td", { class: "num" }, num(r.v_max, 2)),
    el("td", { class: "num" }, num(summary.fastest_lap_s, 2)),
    el("td", { class: "num" }, num(summary.mean_abs_ltr, 3)),
    el("td", { class: "small" }, when(r.created_at)),
    el("td", {}, stop),
  );
}

function render() {
  const ids = new Set(runs.map((r) => r.id));
  for (const id of [...selected]) if (!ids.has(id)) selected.delete(id);
  $("runs-body").replaceChildren(...runs.map(row));
  const empty = $("runs-empty");
  empty.hidden = runs.length > 0;
  empty.textContent = filterParams().toString() ? "No runs match these filters." : "No runs yet: start one above.";
  $("runs-table").classList.toggle("is-empty", runs.length === 0);
  updateCompareButton();
}

async function refresh() {
  if (loading) return;
  loading = true;
  clearTimeout(timer);
  try {
    const q = filterParams();
    runs = await api(`/api/runs${q.toString() ? `?${q}` : ""}`);
    const signature = JSON.stringify(runs.map((r) => [r.id, r.status, r.laps_completed, r.error, r.summary && r.summary.fastest_lap_s]));
    if (signature !== lastSignature) { lastSignature = signature; render(); }
    showMsg($("runs-msg"), "");
  } catch (err) {
    showMsg($("runs-msg"), `Could not load the runs: ${errorText(err)}`);
  } finally {
    loading = false;
    // Fast while a run is live, slow otherwise (runs started elsewhere still show up).
    timer = setTimeout(refresh, runs.some((r) => LIVE.includes(r.status)) ? 1000 : 5000);
  }
}

async function stopRun(id) {
  try {
    const r = await api(`/api/runs/${id}/stop`, { method: "POST", auth: true });
    showMsg($("control-msg"), `Run ${id}: ${r.status}.`, "ok");
  } catch (err) {
    showMsg($("control-msg"), `Could not stop run ${id}: ${errorText(err)}`);
  }
  refresh();
}

async function startRun(e) {
  e.preventDefault();
  const f = e.target;
  const body = {
    track_id: Number(f.track_id.value),
    plant: f.plant.value,
    roll: f.roll.value === "on",
    laps: Number(f.laps.value),
    seed: Number(f.seed.value || 0),
    realtime: f.realtime.checked,
  };
  if (f.v_max.value !== "") body.v_max = Number(f.v_max.value);
  // The model-based low level is the server's default; a policy is sent only with its kind.
  if (f.lowlevel.value !== "model") body.lowlevel = f.lowlevel.value;
  if (f.lowlevel.value === "policy" && f.policy.value !== "") body.policy = f.policy.value;
  if (!Number.isInteger(body.track_id)) { showMsg($("control-msg"), "Choose a track first."); return; }
  const btn = $("start-btn");
  btn.disabled = true;
  try {
    const run = await api("/api/runs", { method: "POST", body, auth: true });
    showMsg($("control-msg"), `Run ${run.id} queued: ${rollText(run.roll)}, ${run.plant}, ${run.laps_requested} laps.`, "ok");
    lastSignature = "";
    refresh();
  } catch (err) {
    showMsg($("control-msg"), `Could not start the run: ${errorText(err)}`);
  } finally {
    btn.disabled = false;
  }
}

async function estop() {
  try {
    const r = await api("/api/estop", { method: "POST", auth: true });
    showMsg($("control-msg"), r.stopped.length ? `E-stop: stopped run(s) ${r.stopped.join(", ")}.` : "E-stop: no run was live.", "warn");
  } catch (err) {
    showMsg($("control-msg"), `E-stop failed: ${errorText(err)}`);
  }
  refresh();
}

// The start form's ranges are the server's run-input limits (controller/run_inputs.py), so the
// browser refuses what the server would and offers everything it accepts.
async function loadLimits() {
  try {
    const lim = await api("/api/limits");
    const set = (input, attrs) => { for (const [k, v] of Object.entries(attrs)) input.setAttribute(k, String(v)); };
    set($("f-laps"), { min: lim.laps.min, max: lim.laps.max, step: lim.laps.step });
    set($("f-vmax"), { min: lim.v_max.ui_min, max: lim.v_max.max, step: lim.v_max.step, placeholder: lim.v_max.default.toFixed(1) });
    set($("f-seed"), { min: lim.seed.min, max: lim.seed.max, step: lim.seed.step });
    $("f-lowlevel").replaceChildren(...lim.lowlevel.choices.map((k) => el("option", { value: k }, k)));
    $("f-lowlevel").value = lim.lowlevel.default;
    const dflt = lim.lowlevel.default_policy ? `default (${lim.lowlevel.default_policy})` : "default";
    $("f-policy").replaceChildren(el("option", { value: "" }, dflt), ...lim.policies.map((p) => el("option", { value: p }, p)));
    lowlevelState();
  } catch (err) {
    showMsg($("control-msg"), `Could not load the run limits: ${errorText(err)}`);
  }
}

// The policy select applies to the policy low level only.
function lowlevelState() {
  $("f-policy").disabled = $("f-lowlevel").value !== "policy";
}

function init() {
  const plants = CONFIG.plants.map((p) => el("option", { value: p }, p));
  $("f-plant").replaceChildren(...plants);
  $("flt-plant").append(...CONFIG.plants.map((p) => el("option", { value: p }, p)));
  $("flt-status").append(...CONFIG.run_statuses.map((s) => el("option", { value: s }, s)));
  loadLimits();
  restoreFilters();
  tokenState();
  $("token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    const v = $("token").value.trim();
    if (!v) { showMsg($("control-msg"), "Type the operator token first."); return; }
    setToken(v);
    $("token").value = "";
    tokenState();
    showMsg($("control-msg"), "Operator token saved.", "ok");
  });
  $("token-clear").addEventListener("click", () => { setToken(""); tokenState(); showMsg($("control-msg"), "Operator token forgotten.", "info"); });
  $("start-form").addEventListener("submit", startRun);
  $("f-lowlevel").addEventListener("change", lowlevelState);
  $("estop-btn").addEventListener("click", estop);
  $("filters").addEventListener("change", () => {
    const q = filterParams().toString();
    history.replaceState(null, "", q ? `/?${q}` : "/");
    lastSignature = "";
    refresh();
  });
  $("compare-btn").addEventListener("click", () => {
    const t = compareTarget();
    if (t) location.href = `/compare?a=${t.a}&b=${t.b}`;
  });
  loadTracks().then(() => restoreFilters());
  refresh();
}

init();
