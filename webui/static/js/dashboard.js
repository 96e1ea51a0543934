// Dashboard: start / stop / e-stop panel and the runs table (filters, tags, pages of runs,
// notes and tags edited in place, delete, select two, compare).
import {
  ApiError, CONFIG, LIVE, abPair, api, badge, checkToken, el, errorText, getToken, num, rollText, setToken, showMsg, when,
} from "./api.js";

const $ = (id) => document.getElementById(id);
const PAGE = 50; // the API's default page (GET /api/runs?limit)
const TAG = /^[A-Za-z0-9_.:-]{1,40}$/; // the store's rule (server/db/run_reads.py)
const selected = new Map(); // run id -> run, in the order ticked; kept across pages
let runs = [];
let total = 0;
let offset = 0;
let tags = []; // the tag filter: runs having all of them
let editor = null; // {id, node}: the open notes/tags form
let lastSignature = "";
let timer = null;
let loading = false;
let loadFailed = false; // the runs-msg shows a failed load (cleared by the next good one)

function filterParams() {
  const q = new URLSearchParams();
  if ($("flt-track").value) q.set("track_id", $("flt-track").value);
  if ($("flt-plant").value) q.set("plant", $("flt-plant").value);
  if ($("flt-roll").value) q.set("roll", $("flt-roll").value);
  if ($("flt-status").value) q.set("status", $("flt-status").value);
  for (const t of tags) q.append("tag", t);
  return q;
}

function pageParams() {
  const q = filterParams();
  if (offset) q.set("offset", String(offset));
  return q;
}

function restoreFilters() {
  const q = new URLSearchParams(location.search);
  for (const [id, key] of [["flt-track", "track_id"], ["flt-plant", "plant"], ["flt-roll", "roll"], ["flt-status", "status"]]) {
    if (q.has(key)) $(id).value = q.get(key);
  }
  tags = q.getAll("tag").filter((t) => TAG.test(t));
  offset = Math.max(0, Number.parseInt(q.get("offset") || "0", 10) || 0);
}

function saveFilters() {
  const q = pageParams().toString();
  history.replaceState(null, "", q ? `/?${q}` : "/");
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
  const [a, b] = abPair([...selected.values()]);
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

// --- tags ---------------------------------------------------------------------------------

function setTagFilter(next) {
  tags = [...new Set(next)].sort();
  offset = 0;
  renderTagFilter();
  saveFilters();
  lastSignature = "";
  refresh();
}

function renderTagFilter() {
  const box = $("tag-filter");
  box.hidden = tags.length === 0;
  box.replaceChildren(
    el("span", { class: "muted small" }, "Runs tagged"),
    ...tags.map((t) => el("span", { class: "chip active", dataset: { tag: t } }, t,
      el("button", { type: "button", title: `remove ${t} from the filter`, "aria-label": `remove tag filter ${t}`,
        onclick: () => setTagFilter(tags.filter((x) => x !== t)) }, "×"))),
    el("button", { type: "button", class: "small", id: "tag-clear", onclick: () => setTagFilter([]) }, "any tag"),
  );
}

function addTypedTag() {
  const input = $("flt-tag");
  const t = input.value.trim();
  if (!t) return;
  if (!TAG.test(t)) {
    showMsg($("runs-msg"), `"${t}" is not a tag: 1-40 letters, digits and _ . : - only.`);
    return;
  }
  input.value = "";
  showMsg($("runs-msg"), "");
  setTagFilter([...tags, t]);
}

// "12-22 05:41" in local time (the year and seconds in the cell's title): a narrow column, so
// the table fits its panel.
function shortWhen(iso) {
  const d = iso ? new Date(iso) : null;
  if (!d || Number.isNaN(d.getTime())) return "–";
  const two = (x) => String(x).padStart(2, "0");
  return `${two(d.getMonth() + 1)}-${two(d.getDate())} ${two(d.getHours())}:${two(d.getMinutes())}`;
}

function parseTags(text) {
  return text.split(/[\s,]+/).filter(Boolean);
}

// --- the runs table -----------------------------------------------------------------------

function row(r) {
  const live = LIVE.includes(r.status);
  const box = el("input", {
    type: "checkbox", class: "pick", "aria-label": `select run ${r.id}`, checked: selected.has(r.id),
    onchange: (e) => {
      if (e.target.checked) selected.set(r.id, r); else selected.delete(r.id);
      e.target.closest("tr").classList.toggle("picked", e.target.checked);
      updateCompareButton();
    },
  });
  const summary = r.summary || {};
  const chips = (r.tags || []).map((t) => el("button", {
    type: "button", class: "chip", dataset: { tag: t }, title: `show the runs tagged ${t}`,
    onclick: () => { if (!tags.includes(t)) setTagFilter([...tags, t]); },
  }, t));
  const actions = [
    live ? el("button", { type: "button", class: "small danger-outline", onclick: () => stopRun(r.id) }, "Stop") : null,
    el("button", { type: "button", class: "small edit-btn", title: "Edit the notes and tags", onclick: () => openEditor(r) }, "Edit"),
    el("button", {
      type: "button", class: "small danger-outline delete-btn", disabled: live,
      title: live ? "A live run cannot be deleted: stop it first" : "Delete the run with its laps and samples",
      onclick: () => deleteRun(r),
    }, "Delete"),
  ];
  return el("tr", { dataset: { runId: String(r.id), status: r.status }, class: selected.has(r.id) ? "picked" : "" },
    el("td", {}, box),
    el("td", {}, el("a", { href: `/runs/${r.id}` }, `#${r.id}`)),
    el("td", {}, r.track_name || `track ${r.track_id}`),
    el("td", {}, r.plant),
    el("td", {}, el("span", { class: r.roll ? "roll-on" : "roll-off" }, rollText(r.roll))),
    el("td", { class: "status-cell", title: r.error || "" }, badge(r.status), r.error ? el("span", { class: "err-note" }, " ⚠") : null),
    el("td", { class: "num" }, `${r.laps_completed}/${r.laps_requested}`),
    el("td", { class: "num col-vmax" }, num(r.v_max, 2)),
    el("td", { class: "num" }, num(summary.fastest_lap_s, 2)),
    el("td", { class: "num col-ltr" }, num(summary.mean_abs_ltr, 3)),
    el("td", { class: "tags" }, chips),
    el("td", { class: "notes", title: r.notes || "" }, r.notes || ""),
    el("td", { class: "small col-created", title: when(r.created_at) }, shortWhen(r.created_at)),
    el("td", { class: "actions" }, el("div", {}, actions)),
  );
}

function openEditor(r) {
  if (editor && editor.id === r.id) return;
  const notes = el("textarea", { name: "notes", maxlength: "2000", "aria-label": `notes of run ${r.id}` });
  notes.value = r.notes || "";
  const tagInput = el("input", { type: "text", name: "tags", spellcheck: "false", value: (r.tags || []).join(" "),
    placeholder: "wind tyres:new", "aria-label": `tags of run ${r.id}` });
  const msg = el("div", { class: "msg", role: "status" });
  const form = el("form", { class: "edit-form", autocomplete: "off" },
    el("label", {}, "Notes", notes),
    el("label", { title: "Separated by spaces or commas; each 1-40 letters, digits and _ . : -" }, "Tags", tagInput),
    el("button", { type: "submit", class: "primary small" }, "Save"),
    el("button", { type: "button", class: "small", onclick: closeEditor }, "Cancel"),
    msg);
  form.addEventListener("submit", (e) => { e.preventDefault(); saveEdit(r.id, notes.value, parseTags(tagInput.value), msg); });
  const node = el("tr", { class: "edit-row", dataset: { runId: String(r.id) } }, el("td", { colspan: "14" }, form));
  editor = { id: r.id, node };
  render();
  notes.focus();
}

function closeEditor() {
  editor = null;
  render();
}

async function saveEdit(id, notes, newTags, msg) {
  const bad = newTags.find((t) => !TAG.test(t));
  if (bad !== undefined) { showMsg(msg, `"${bad}" is not a tag: 1-40 letters, digits and _ . : - only.`); return; }
  try {
    await api(`/api/runs/${id}`, { method: "PATCH", body: { notes, tags: newTags }, auth: true });
    editor = null;
    showMsg($("runs-msg"), `Run ${id}: notes and tags saved.`, "ok");
    lastSignature = "";
    await refresh();
  } catch (err) {
    showMsg(msg, `Could not save run ${id}: ${errorText(err)}`);
  }
}

async function deleteRun(r) {
  const what = `Delete run ${r.id} (${r.plant}, ${rollText(r.roll)}, ${r.status}) with its laps and samples? This cannot be undone.`;
  if (!window.confirm(what)) return;
  try {
    await api(`/api/runs/${r.id}`, { method: "DELETE", auth: true });
    selected.delete(r.id);
    if (editor && editor.id === r.id) editor = null;
    showMsg($("runs-msg"), `Run ${r.id} deleted.`, "ok");
    lastSignature = "";
    await refresh();
  } catch (err) {
    showMsg($("runs-msg"), `Could not delete run ${r.id}: ${errorText(err)}`);
  }
}

function renderPager() {
  const first = runs.length ? offset + 1 : 0;
  $("runs-range").textContent = total ? `runs ${first}-${offset + runs.length} of ${total}` : "";
  $("page-prev").disabled = offset === 0;
  $("page-next").disabled = offset + runs.length >= total;
  $("runs-range").closest(".pager").hidden = total === 0;
}

function render() {
  const rows = [];
  for (const r of runs) {
    if (selected.has(r.id)) selected.set(r.id, r);
    rows.push(row(r));
    if (editor && editor.id === r.id) rows.push(editor.node);
  }
  $("runs-body").replaceChildren(...rows);
  const empty = $("runs-empty");
  empty.hidden = runs.length > 0;
  empty.textContent = filterParams().toString() ? "No runs match these filters." : "No runs yet: start one above.";
  $("runs-table").classList.toggle("is-empty", runs.length === 0);
  renderPager();
  updateCompareButton();
}

// One page of the list; the total comes in the X-Total-Count header, which api() does not show.
async function fetchRuns(path) {
  let resp;
  try {
    resp = await fetch(path, { headers: { Accept: "application/json" } });
  } catch (err) {
    throw new ApiError(0, `The server cannot be reached (${err.message}).`);
  }
  const data = await resp.json().catch(() => null);
  if (!resp.ok) throw new ApiError(resp.status, (data && typeof data.detail === "string" && data.detail) || `${resp.status} ${resp.statusText}`);
  return { page: data, count: Number(resp.headers.get("X-Total-Count") ?? data.length) };
}

async function refresh() {
  if (loading) return;
  loading = true;
  clearTimeout(timer);
  try {
    const q = pageParams();
    let got = await fetchRuns(`/api/runs${q.toString() ? `?${q}` : ""}`);
    if (!got.page.length && offset > 0 && got.count > 0) { // the last page emptied (a delete): step back
      offset = Math.floor((got.count - 1) / PAGE) * PAGE;
      saveFilters();
      got = await fetchRuns(`/api/runs?${pageParams()}`);
    }
    runs = got.page;
    total = got.count;
    const signature = JSON.stringify([offset, total, runs.map((r) => [r.id, r.status, r.laps_completed, r.error, r.notes, r.tags,
      r.summary && r.summary.fastest_lap_s])]);
    // An open edit form keeps its row while the user types in it (re-rendering would move the focus).
    const typing = editor && editor.node.contains(document.activeElement);
    if (signature !== lastSignature && !typing) { lastSignature = signature; render(); }
    if (loadFailed) { loadFailed = false; showMsg($("runs-msg"), ""); }
  } catch (err) {
    loadFailed = true;
    showMsg($("runs-msg"), `Could not load the runs: ${errorText(err)}`);
  } finally {
    loading = false;
    // Fast while a run is live, slow otherwise (runs started elsewhere still show up).
    timer = setTimeout(refresh, runs.some((r) => LIVE.includes(r.status)) ? 1000 : 5000);
  }
}

function goPage(delta) {
  offset = Math.max(0, offset + delta * PAGE);
  saveFilters();
  lastSignature = "";
  refresh();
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
  if (f.plant.value === "go2w" && f.onboard.checked) body.onboard = true;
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
    const r = await api("/api/estop", { method: "POST", auth: "optional" });
    const studies = (r.studies || []).length ? ` and study(ies) ${r.studies.join(", ")}` : "";
    showMsg($("control-msg"), r.stopped.length || studies ? `E-stop: stopped run(s) ${r.stopped.join(", ") || "none"}${studies}.` : "E-stop: no run was live.", "warn");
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

// The policy select applies to the policy low level only; "on board" to the robot (go2w) only.
function lowlevelState() {
  $("f-policy").disabled = $("f-lowlevel").value !== "policy";
  $("f-onboard").disabled = $("f-plant").value !== "go2w";
}

function init() {
  const plants = CONFIG.plants.map((p) => el("option", { value: p }, p));
  $("f-plant").replaceChildren(...plants);
  $("flt-plant").append(...CONFIG.plants.map((p) => el("option", { value: p }, p)));
  $("flt-status").append(...CONFIG.run_statuses.map((s) => el("option", { value: s }, s)));
  loadLimits();
  restoreFilters();
  tokenState();
  $("token-form").addEventListener("submit", async (e) => {
    e.preventDefault();
    const v = $("token").value.trim();
    if (!v) { showMsg($("control-msg"), "Type the operator token first."); return; }
    // Checked against the server first: a wrong token is refused here, not at the first start.
    const wrong = await checkToken(v);
    if (wrong) { showMsg($("control-msg"), wrong); return; }
    setToken(v);
    $("token").value = "";
    tokenState();
    showMsg($("control-msg"), "Operator token checked with the server and saved.", "ok");
  });
  $("token-clear").addEventListener("click", () => { setToken(""); tokenState(); showMsg($("control-msg"), "Operator token forgotten.", "info"); });
  $("start-form").addEventListener("submit", startRun);
  $("f-lowlevel").addEventListener("change", lowlevelState);
  $("f-plant").addEventListener("change", lowlevelState);
  $("estop-btn").addEventListener("click", estop);
  $("filters").addEventListener("change", (e) => {
    if (e.target.id === "flt-tag") return; // a typed tag counts on Enter
    offset = 0;
    saveFilters();
    lastSignature = "";
    refresh();
  });
  $("filters").addEventListener("submit", (e) => { e.preventDefault(); addTypedTag(); });
  $("page-prev").addEventListener("click", () => goPage(-1));
  $("page-next").addEventListener("click", () => goPage(1));
  $("compare-btn").addEventListener("click", () => {
    const t = compareTarget();
    if (t) location.href = `/compare?a=${t.a}&b=${t.b}`;
  });
  loadTracks().then(() => restoreFilters());
  renderTagFilter();
  refresh();
}

init();
