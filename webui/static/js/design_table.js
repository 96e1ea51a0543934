// The track designer's table of items: a row per control point (x, y) or segment (kind,
// length, radius), each number an input; values are updated in place while the rows stay the
// same, so a field being typed in keeps its focus. The page owns the edits (`wireTable`'s calls).

import { el } from "./api.js";

const segKind = ([, r]) => (r === 0 ? "straight" : r > 0 ? "left" : "right");

export function paintTable(table, doc, selected) {
  const segs = doc.kind === "segments";
  const items = segs ? doc.segments : doc.points;
  const fields = segs ? ["length", "radius"] : ["x", "y"];
  const kind = segs ? "segments" : "points";
  document.getElementById("items-title").textContent = `${segs ? "Segments" : "Control points"} (${items.length})`;
  const rows = table.querySelectorAll("tbody tr");
  if (table.dataset.kind === kind && rows.length === items.length) {
    rows.forEach((row, i) => {
      row.classList.toggle("picked", i === selected);
      row.querySelectorAll("input").forEach((input, k) => {
        if (input !== document.activeElement) input.value = String(items[i][k]);
      });
      if (segs) row.children[1].textContent = segKind(items[i]);
    });
  } else {
    table.dataset.kind = kind;
    const cols = segs ? ["#", "kind", "length [m]", "radius [m]", ""] : ["#", "x [m]", "y [m]", ""];
    table.querySelector("thead").replaceChildren(el("tr", {}, cols.map((c) => el("th", {}, c))));
    table.querySelector("tbody").replaceChildren(...items.map((item, i) => {
      const inputs = fields.map((f, k) => el("td", {}, el("input", { type: "number", step: "any", value: String(item[k]),
        dataset: { field: f, index: String(i) }, "aria-label": `${f} of ${segs ? "segment" : "point"} ${i}` })));
      const del = el("td", {}, el("button", { type: "button", class: "small", title: "delete", dataset: { del: String(i) } }, "×"));
      return el("tr", { dataset: { index: String(i) }, class: i === selected ? "picked" : "" }, el("td", {}, String(i)),
        segs ? [el("td", {}, segKind(item))] : [], inputs, del);
    }));
  }
  const empty = document.getElementById("items-empty");
  empty.hidden = items.length > 0;
  empty.textContent = segs ? "No segments: add a straight or an arc above." : "No points: click on the grid to add some.";
  const picked = table.querySelector("tr.picked");
  if (picked && !table.contains(document.activeElement)) picked.scrollIntoView({ block: "nearest" });
}

// on = {field(i, name, text), remove(i), pick(i)}: a number typed (applied on change: Enter,
// Tab or leaving the field), a row's delete button, a row clicked.
export function wireTable(table, on) {
  const tbody = table.querySelector("tbody");
  tbody.addEventListener("change", (e) => {
    const d = e.target.dataset;
    if (d && d.field) on.field(Number(d.index), d.field, e.target.value);
  });
  tbody.addEventListener("keydown", (e) => { if (e.key === "Enter" && e.target.dataset.field) e.target.blur(); });
  tbody.addEventListener("click", (e) => {
    const del = e.target.closest("[data-del]");
    if (del) { on.remove(Number(del.dataset.del)); return; }
    const row = e.target.closest("tr[data-index]");
    if (row) on.pick(Number(row.dataset.index));
  });
}
