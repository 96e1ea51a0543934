// The dashboard's runs table: filters kept in the address, the tag filter, pages of runs
// refreshed while the page is open, two runs selected for a comparison, and the row actions
// (stop, edit notes and tags, delete). Rows are built by runs_row.js.
import { ApiError, CONFIG, LIVE, abPair, api, el, errorText, rollText, showMsg } from "./api.js";
import { TAG, badTagText, editRow, runRow } from "./runs_row.js";

const $ = (id) => document.getElementById(id);
const PAGE = 50; // the API's default page (GET /api/runs?limit)
const selected = new Map(); // run id -> run, in the order ticked; kept across pages
let runs = [];
let total = 0;
let offset = 0;
let tags = []; // the tag filter: runs having all of them
let editor = null; // {id, node}: the open notes/tags form
let lastSignature = "";
let timer = null;
let loading = false;
let asked = false; // a refresh was asked for while one was loading: run again when it ends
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

// The filters and page from the address (again once the track filter has its options).
export function restoreFilters() {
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
  refreshRuns({ redraw: true });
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
    showMsg($("runs-msg"), badTagText(t));
    return;
  }
  input.value = "";
  showMsg($("runs-msg"), "");
  setTagFilter([...tags, t]);
}

// --- the row actions ----------------------------------------------------------------------

function openEditor(r) {
  if (editor && editor.id === r.id) return;
  const form = editRow(r, { save: (notes, newTags, msg) => saveEdit(r.id, notes, newTags, msg), cancel: closeEditor });
  editor = { id: r.id, node: form.node };
  render();
  form.focus();
}

function closeEditor() {
  editor = null;
  render();
}

async function saveEdit(id, notes, newTags, msg) {
  try {
    await api(`/api/runs/${id}`, { method: "PATCH", body: { notes, tags: newTags }, auth: true });
    editor = null;
    showMsg($("runs-msg"), `Run ${id}: notes and tags saved.`, "ok");
    await refreshRuns({ redraw: true });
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
    await refreshRuns({ redraw: true });
  } catch (err) {
    showMsg($("runs-msg"), `Could not delete run ${r.id}: ${errorText(err)}`);
  }
}

async function stopRun(id) {
  try {
    const r = await api(`/api/runs/${id}/stop`, { method: "POST", auth: true });
    showMsg($("control-msg"), `Run ${id}: ${r.status}.`, "ok");
  } catch (err) {
    showMsg($("control-msg"), `Could not stop run ${id}: ${errorText(err)}`);
  }
  refreshRuns();
}

function row(r) {
  return runRow(r, selected.has(r.id), {
    pick: (checked) => {
      if (checked) selected.set(r.id, r); else selected.delete(r.id);
      updateCompareButton();
    },
    tag: (t) => { if (!tags.includes(t)) setTagFilter([...tags, t]); },
    stop: () => stopRun(r.id),
    edit: () => openEditor(r),
    remove: () => deleteRun(r),
  });
}

// --- the page of runs ---------------------------------------------------------------------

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

// The list has the stored rows only: a running run's stage (the raceline planned for it, the MPC
// built, the out-lap, lap k of n, with progress) is in its own GET /api/runs/{id} (live field).
// At most max_concurrent_runs run at once, so these are few; one that fails shows no stage.
async function addLiveStages(page) {
  await Promise.all(page.filter((r) => r.status === "running").map(async (r) => {
    try { r.live = (await api(`/api/runs/${r.id}`)).live || null; } catch { r.live = null; }
  }));
}

// Reload the page of runs now; redraw: render it even if nothing changed (after an edit, a
// new filter or page), since the last load's rows were built for the old state.
export async function refreshRuns({ redraw = false } = {}) {
  if (redraw) lastSignature = "";
  if (loading) { asked = true; return; }
  loading = true;
  asked = false;
  clearTimeout(timer);
  try {
    const q = pageParams();
    let got = await fetchRuns(`/api/runs${q.toString() ? `?${q}` : ""}`);
    // The page or the filters changed while this page loaded (a click on "next" during the
    // periodic refresh): its rows are not what the pager will say; load the page asked for.
    if (q.toString() !== pageParams().toString()) { asked = true; return; }
    if (!got.page.length && offset > 0 && got.count > 0) { // the last page emptied (a delete): step back
      offset = Math.floor((got.count - 1) / PAGE) * PAGE;
      saveFilters();
      got = await fetchRuns(`/api/runs?${pageParams()}`);
    }
    runs = got.page;
    total = got.count;
    await addLiveStages(runs);
    const signature = JSON.stringify([offset, total, runs.map((r) => [r.id, r.status, r.laps_completed, r.error, r.notes, r.tags,
      r.summary && r.summary.fastest_lap_s, r.live && r.live.stage])]);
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
    timer = setTimeout(refreshRuns, asked ? 0 : runs.some((r) => LIVE.includes(r.status)) ? 1000 : 5000);
  }
}

function goPage(delta) {
  offset = Math.max(0, offset + delta * PAGE);
  saveFilters();
  refreshRuns({ redraw: true });
}

export function initRunsTable() {
  $("flt-plant").append(...CONFIG.plants.map((p) => el("option", { value: p }, p)));
  $("flt-status").append(...CONFIG.run_statuses.map((s) => el("option", { value: s }, s)));
  restoreFilters();
  $("filters").addEventListener("change", (e) => {
    if (e.target.id === "flt-tag") return; // a typed tag counts on Enter
    offset = 0;
    saveFilters();
    refreshRuns({ redraw: true });
  });
  $("filters").addEventListener("submit", (e) => { e.preventDefault(); addTypedTag(); });
  $("page-prev").addEventListener("click", () => goPage(-1));
  $("page-next").addEventListener("click", () => goPage(1));
  $("compare-btn").addEventListener("click", () => {
    const t = compareTarget();
    if (t) location.href = `/compare?a=${t.a}&b=${t.b}`;
  });
  renderTagFilter();
  refreshRuns();
}
