// One row of the dashboard's runs table and the form that edits a run's notes and tags in
// place: DOM built from a run, its actions handed in by the table (runs_table.js).
import { LIVE, badge, el, num, rollText, showMsg, when } from "./api.js";
import { stageLine } from "./stage.js";

export const TAG = /^[A-Za-z0-9_.:-]{1,40}$/; // the store's rule (server/db/run_reads.py)

export function badTagText(t) {
  return `"${t}" is not a tag: 1-40 letters, digits and _ . : - only.`;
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

// on: {pick(checked), tag(t), stop(), edit(), remove()}: what the row's controls do.
export function runRow(r, picked, on) {
  const live = LIVE.includes(r.status);
  const box = el("input", {
    type: "checkbox", class: "pick", "aria-label": `select run ${r.id}`, checked: picked,
    onchange: (e) => {
      e.target.closest("tr").classList.toggle("picked", e.target.checked);
      on.pick(e.target.checked);
    },
  });
  const summary = r.summary || {};
  const chips = (r.tags || []).map((t) => el("button", {
    type: "button", class: "chip", dataset: { tag: t }, title: `show the runs tagged ${t}`, onclick: () => on.tag(t),
  }, t));
  const actions = [
    live ? el("button", { type: "button", class: "small danger-outline", onclick: on.stop }, "Stop") : null,
    el("button", { type: "button", class: "small edit-btn", title: "Edit the notes and tags", onclick: on.edit }, "Edit"),
    el("button", {
      type: "button", class: "small danger-outline delete-btn", disabled: live,
      title: live ? "A live run cannot be deleted: stop it first" : "Delete the run with its laps and samples",
      onclick: on.remove,
    }, "Delete"),
  ];
  return el("tr", { dataset: { runId: String(r.id), status: r.status }, class: picked ? "picked" : "" },
    el("td", {}, box),
    el("td", {}, el("a", { href: `/runs/${r.id}` }, `#${r.id}`)),
    el("td", {}, r.track_name || `track ${r.track_id}`),
    el("td", {}, r.plant),
    el("td", {}, el("span", { class: r.roll ? "roll-on" : "roll-off" }, rollText(r.roll))),
    el("td", { class: "status-cell", title: r.error || "" }, badge(r.status), r.error ? el("span", { class: "err-note" }, " ⚠") : null,
      r.live && r.live.stage ? stageLine(r.live.stage) : null), // the table reads a live run's stage (runs_table.js)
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

// The edit row under a run's row: {node, focus()}. save(notes, tags, msg) is called with the
// typed tags once they all pass the store's rule; the form's own message line shows the rest.
export function editRow(r, { save, cancel }) {
  const notes = el("textarea", { name: "notes", maxlength: "2000", "aria-label": `notes of run ${r.id}` });
  notes.value = r.notes || "";
  const tagInput = el("input", { type: "text", name: "tags", spellcheck: "false", value: (r.tags || []).join(" "),
    placeholder: "wind tyres:new", "aria-label": `tags of run ${r.id}` });
  const msg = el("div", { class: "msg", role: "status" });
  const form = el("form", { class: "edit-form", autocomplete: "off" },
    el("label", {}, "Notes", notes),
    el("label", { title: "Separated by spaces or commas; each 1-40 letters, digits and _ . : -" }, "Tags", tagInput),
    el("button", { type: "submit", class: "primary small" }, "Save"),
    el("button", { type: "button", class: "small", onclick: cancel }, "Cancel"),
    msg);
  form.addEventListener("submit", (e) => {
    e.preventDefault();
    const tags = parseTags(tagInput.value);
    const bad = tags.find((t) => !TAG.test(t));
    if (bad !== undefined) { showMsg(msg, badTagText(bad)); return; }
    save(notes.value, tags, msg);
  });
  const node = el("tr", { class: "edit-row", dataset: { runId: String(r.id) } }, el("td", { colspan: "14" }, form));
  return { node, focus: () => notes.focus() };
}
