// The track designer page (/tracks/design, ?id=N to edit a stored track): a top-down SVG editor
// of both kinds of track. Every pointer event is queued as it comes (its world position taken
// in the view the user saw) and applied in order by one drain; drawing is coalesced to a frame,
// so a slow frame delays the picture, never drops an input. Validity is the server's check,
// asked after each change (the newest answer wins); saving, files and the raceline: design_io.js.

import { api, errorText, showMsg } from "./api.js";
import * as M from "./design_model.js";
import { paintTable, wireTable } from "./design_table.js";
import { DesignView } from "./design_view.js";
import { wireIO } from "./design_io.js";

const $ = (id) => document.getElementById(id);
const CLICK_PX = 4; // a press that moves less is a click

// The page's state: the document, its history, the selection, the gesture in progress, the
// queued pointer events, and the server's last check (with the body it was for).
const S = {
  doc: M.newDoc("points"), id: null, history: new M.History(), selected: null, gesture: null, queue: [],
  draining: false, check: null, checkKey: null, checkSeq: 0, checkTimer: null, checkedAt: 0, savedKey: null,
  raceline: null, racelineKey: null, jobBusy: false, tableDirty: true, frame: 0,
};
const svg = $("design-svg");
const view = new DesignView(svg);
const step = () => Number($("snap-step").value);
const snapping = () => $("snap").checked;
const snapped = ([x, y]) => (snapping() ? [M.snap(x, step()), M.snap(y, step())] : [x, y]);
const bodyKey = () => JSON.stringify(M.trackBody(S.doc));

// --- the pointer queue ---------------------------------------------------------------------

function enqueue(e) {
  if (e.type === "pointermove" && e.buttons === 0 && !S.gesture && !S.queue.length) return; // hover: no edit
  const d = e.target && e.target.dataset ? e.target.dataset : {};
  S.queue.push({ type: e.type, id: e.pointerId, button: e.button, shift: e.shiftKey, px: [e.clientX, e.clientY],
    world: view.toWorld(e.clientX, e.clientY), handle: d.handle !== undefined ? Number(d.handle) : null,
    segment: d.segment !== undefined ? Number(d.segment) : null });
  if (e.type === "pointerdown") {
    // A field being typed in is applied first (its change is an edit before this click).
    if (document.activeElement && document.activeElement.closest("input, select")) document.activeElement.blur();
    e.preventDefault();
    try { svg.setPointerCapture(e.pointerId); } catch { /* a synthetic pointer: nothing to capture */ }
  }
  svg.dataset.pending = String(S.queue.length);
  if (!S.draining) {
    S.draining = true;
    queueMicrotask(drain);
  }
}

function drain() {
  while (S.queue.length) {
    const ev = S.queue.shift();
    try { handle(ev); } catch (err) { showMsg($("save-msg"), errorText(err)); }
  }
  S.draining = false;
  svg.dataset.pending = "0";
}

const far = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1]) > CLICK_PX;

function handle(ev) {
  const g = S.gesture;
  if (ev.type === "pointerdown") {
    if (g && g.id !== ev.id) finish(g, null); // another pointer: end the first where it was
    if (ev.button === 1 || ev.button === 2 || ev.shift) S.gesture = { kind: "pan", id: ev.id, last: ev.px };
    else if (ev.handle !== null) {
      select(ev.handle);
      S.gesture = { kind: "drag", id: ev.id, index: ev.handle, start: ev.px, moved: false };
    } else {
      S.gesture = { kind: "click", id: ev.id, start: ev.px, last: ev.px, world: ev.world, segment: ev.segment };
    }
    return;
  }
  if (!g || g.id !== ev.id) return;
  if (ev.type === "pointermove") {
    if (g.kind === "click" && far(ev.px, g.start)) g.kind = "pan"; // a drag of the background pans
    if (g.kind === "pan") {
      view.pan(ev.px[0] - g.last[0], ev.px[1] - g.last[1]);
      g.last = ev.px;
      render();
    } else if (g.kind === "drag" && (g.moved || far(ev.px, g.start))) {
      if (!g.moved) S.history.record(S.doc); // one undo step per drag
      g.moved = true;
      dragTo(g.index, ev.world);
      changed(false);
    }
    return;
  }
  finish(g, ev);
}

function finish(g, ev) {
  S.gesture = null;
  if (g.kind === "click" && ev && ev.type === "pointerup") clickAt(g);
  else if (g.kind === "drag" && g.moved) changed(true);
}

function clickAt(g) {
  if (S.doc.kind === "segments") {
    select(g.segment);
    return;
  }
  const p = snapped(g.world);
  S.history.record(S.doc);
  const i = M.insertIndex(S.doc.points, p, $("append").checked);
  M.insertPoint(S.doc, i, p);
  S.selected = i;
  changed(true);
}

function dragTo(i, world) {
  if (S.doc.kind === "points") {
    const [x, y] = snapped(world);
    S.doc.points[i] = [M.round6(x), M.round6(y)];
  } else {
    const { nodes } = M.chain(S.doc.segments);
    let l = M.lengthTowards(S.doc.segments, nodes, i, world);
    if (snapping()) l = Math.max(step(), M.snap(l, step()));
    S.doc.segments[i][0] = M.round6(l);
  }
}

// --- edits from the toolbar, the table and the keys ---------------------------------------

function edit(fn, { fit = false } = {}) {
  S.history.record(S.doc);
  fn(S.doc);
  if (fit) fitView();
  changed(true);
}

function replaceDoc(doc, id = null) {
  edit(() => { S.doc = doc; S.id = id; S.selected = null; S.check = null; }, { fit: true });
}

function select(i) {
  S.selected = i === null || i === undefined || i < 0 || i >= M.itemCount(S.doc) ? null : i;
  S.tableDirty = true;
  render();
}

function undoRedo(which) {
  const doc = which === "undo" ? S.history.undo(S.doc) : S.history.redo(S.doc);
  if (!doc) return;
  S.doc = doc;
  if (S.selected !== null && S.selected >= M.itemCount(doc)) S.selected = null;
  changed(true);
}

function removeSelected() {
  if (S.selected === null) return;
  const i = S.selected;
  edit((doc) => M.removeItem(doc, i));
  S.selected = M.itemCount(S.doc) ? Math.min(i, M.itemCount(S.doc) - 1) : null;
}

function addSegment(kind) {
  if (S.doc.kind !== "segments") return;
  const at = S.selected === null ? S.doc.segments.length : S.selected + 1;
  edit((doc) => doc.segments.splice(at, 0, M.presetSegment(kind)));
  S.selected = at;
}

function nudge(dx, dy) {
  const i = S.selected;
  if (i === null) return;
  if (S.doc.kind === "points") {
    edit((doc) => { doc.points[i] = [M.round6(doc.points[i][0] + dx * step()), M.round6(doc.points[i][1] + dy * step())]; });
  } else if (dy) {
    edit((doc) => { doc.segments[i][0] = M.round6(Math.max(step(), doc.segments[i][0] + dy * step())); });
  }
}

function setField(i, field, text) {
  const v = Number(text);
  const bad = text.trim() === "" || !Number.isFinite(v) || (field === "length" && !(v > 0));
  if (bad) {
    showMsg($("save-msg"), `${field} of ${S.doc.kind === "segments" ? "segment" : "point"} ${i}: ${JSON.stringify(text)} is not ${field === "length" ? "a positive number" : "a number"}`, "warn");
    S.tableDirty = true;
    render();
    return;
  }
  showMsg($("save-msg"), "");
  edit((doc) => {
    if (field === "x" || field === "y") doc.points[i][field === "x" ? 0 : 1] = v;
    else doc.segments[i][field === "length" ? 0 : 1] = v;
  });
}

function fitView() {
  const d = S.doc;
  // A segments track by its arcs' points, not only their ends: a U-turn bulges past both.
  const { nodes } = M.chain(d.segments);
  const list = d.kind === "points" ? d.points : d.segments.flatMap((_, i) => M.segmentPath(d.segments, nodes, i, 0.25));
  const w = d.wl ? Math.max(...d.wl, ...d.wr) : (d.width_m || 0) / 2;
  const box = list.length ? [...list, ...list.map(([x, y]) => [x + w, y + w]), ...list.map(([x, y]) => [x - w, y - w])] : [];
  view.fit(box);
  render();
}

// --- after every change: draw, ask the server ---------------------------------------------

function changed(commit) {
  if (commit) S.tableDirty = true;
  render();
  // A pause of 120 ms asks the server; a drag that goes on asks at least every 400 ms.
  clearTimeout(S.checkTimer);
  S.checkTimer = setTimeout(runCheck, performance.now() - S.checkedAt > 400 ? 0 : 120);
}

async function runCheck() {
  const seq = ++S.checkSeq;
  S.checkedAt = performance.now();
  const key = bodyKey();
  const cheap = M.cheapProblem(S.doc);
  if (cheap) {
    S.check = { ok: false, problem: cheap, outline: null, spots: [] };
    S.checkKey = key;
    render();
    return;
  }
  try {
    const answer = await api("/api/tracks/check", { method: "POST", body: M.trackBody(S.doc) });
    if (seq !== S.checkSeq) return; // a newer edit asked again
    S.check = answer;
    S.checkKey = key;
  } catch (err) {
    if (seq !== S.checkSeq) return;
    S.check = { ok: false, problem: `the track could not be checked: ${errorText(err)}`, outline: null, spots: [] };
    S.checkKey = key;
  }
  render();
}

// Drawing waits for the next frame (or 100 ms when frames are not coming); many changes, one draw.
function render() {
  if (S.frame) return;
  const draw = () => { if (S.frame) { S.frame = 0; paint(); } };
  S.frame = requestAnimationFrame(draw);
  setTimeout(draw, 100);
}

function paint() {
  const key = bodyKey();
  const current = S.checkKey === key;
  const outline = S.check && S.check.outline;
  view.draw(S.doc, { selected: S.selected, outline, stale: !current, spots: current && S.check ? S.check.spots : [],
    raceline: S.racelineKey === key ? S.raceline : null, step: snapping() ? step() : 0.5 });
  svg.dataset.count = String(M.itemCount(S.doc));
  paintValidity(current);
  const segs = S.doc.kind === "segments";
  $("doc-kind").textContent = segs ? "segments" : "control points";
  document.querySelectorAll(".points-only").forEach((n) => { n.hidden = segs; });
  document.querySelectorAll(".segments-only").forEach((n) => { n.hidden = !segs; });
  const dirty = S.savedKey !== key;
  $("doc-state").textContent = `${S.id === null ? "not saved yet" : `track ${S.id}`}${S.id !== null && dirty ? ", unsaved changes" : ""}`;
  $("undo").disabled = !S.history.past.length;
  $("redo").disabled = !S.history.future.length;
  $("delete").disabled = S.selected === null;
  $("raceline").disabled = $("raceline-show").disabled = S.id === null || dirty || S.jobBusy;
  if (document.activeElement !== $("track-name")) $("track-name").value = S.doc.name;
  const width = $("track-width");
  width.disabled = Boolean(S.doc.wl);
  width.title = S.doc.wl ? "this track has a width per point (from a file)" : "";
  if (document.activeElement !== width) width.value = S.doc.wl ? "" : String(S.doc.width_m ?? "");
  width.placeholder = S.doc.wl ? "per point" : "";
  if (S.tableDirty) {
    S.tableDirty = false;
    paintTable($("items"), S.doc, S.selected);
  }
}

function paintValidity(current) {
  const box = $("validity");
  const cheap = M.cheapProblem(S.doc);
  let state;
  let text;
  if (cheap) [state, text] = ["bad", cheap];
  else if (!current || !S.check) [state, text] = ["checking", "checking…"];
  else if (S.check.ok) [state, text] = ["ok", `valid: ${S.check.length_m.toFixed(3)} m of centre line; the robot can race it`];
  else [state, text] = ["bad", S.check.problem];
  box.dataset.state = state;
  showMsg(box, text, state === "ok" ? "ok" : state === "bad" ? "warn" : "info");
}

// --- wiring ---------------------------------------------------------------------------------

for (const type of ["pointerdown", "pointermove", "pointerup", "pointercancel"]) svg.addEventListener(type, enqueue);
svg.addEventListener("contextmenu", (e) => e.preventDefault());
svg.addEventListener("wheel", (e) => {
  e.preventDefault();
  view.zoom(e.deltaY > 0 ? 1.15 : 1 / 1.15, view.toWorld(e.clientX, e.clientY));
  render();
}, { passive: false });

wireTable($("items"), {
  field: setField,
  remove: (i) => { S.selected = i; removeSelected(); },
  pick: (i) => { if (i !== S.selected) { S.selected = i; S.tableDirty = true; render(); } },
});

$("track-name").addEventListener("change", (e) => edit((doc) => { doc.name = e.target.value; }));
$("track-width").addEventListener("change", (e) => {
  const v = Number(e.target.value);
  if (!(v > 0)) { showMsg($("save-msg"), "the width must be a positive number of metres", "warn"); render(); return; }
  edit((doc) => { doc.width_m = v; });
});
$("new-points").addEventListener("click", () => replaceDoc(M.newDoc("points")));
$("new-segments").addEventListener("click", () => replaceDoc(M.newDoc("segments")));
$("undo").addEventListener("click", () => undoRedo("undo"));
$("redo").addEventListener("click", () => undoRedo("redo"));
$("delete").addEventListener("click", removeSelected);
$("fit").addEventListener("click", fitView);
$("snap").addEventListener("change", render);
$("snap-step").addEventListener("change", render);
$("add-straight").addEventListener("click", () => addSegment("straight"));
$("add-left").addEventListener("click", () => addSegment("left"));
$("add-right").addEventListener("click", () => addSegment("right"));

const KEYS = {
  Delete: removeSelected, Backspace: removeSelected, Escape: () => select(null), f: fitView, F: fitView,
  g: () => { $("snap").checked = !$("snap").checked; render(); }, "[": () => select(S.selected === null ? 0 : S.selected - 1),
  "]": () => select(S.selected === null ? 0 : S.selected + 1), ArrowLeft: () => nudge(-1, 0), ArrowRight: () => nudge(1, 0),
  ArrowUp: () => nudge(0, 1), ArrowDown: () => nudge(0, -1), s: () => addSegment("straight"), l: () => addSegment("left"),
  r: () => addSegment("right"),
};
KEYS.G = KEYS.g;

document.addEventListener("keydown", (e) => {
  const typing = e.target.closest && e.target.closest("input, textarea, select");
  const mod = e.ctrlKey || e.metaKey;
  if (mod && e.key.toLowerCase() === "s") { e.preventDefault(); $("save").click(); return; }
  if (typing) return; // the field's own keys (its own undo too)
  if (mod && e.key.toLowerCase() === "z") { e.preventDefault(); undoRedo(e.shiftKey ? "redo" : "undo"); return; }
  if (mod && e.key.toLowerCase() === "y") { e.preventDefault(); undoRedo("redo"); return; }
  if (mod || e.altKey) return;
  const fn = KEYS[e.key];
  if (fn) { e.preventDefault(); fn(); }
});

async function start() {
  const id = new URLSearchParams(location.search).get("id");
  if (id !== null) {
    try {
      const row = await api(`/api/tracks/${encodeURIComponent(id)}`);
      S.doc = M.docFromTrack(row.name, row.data);
      S.id = row.id;
      S.savedKey = bodyKey();
    } catch (err) {
      showMsg($("save-msg"), `Track ${id}: ${errorText(err)}; a new track instead.`);
    }
  }
  wireIO({ state: S, bodyKey, replaceDoc, render });
  fitView();
  changed(true);
  document.body.dataset.ready = "true";
}

start();
