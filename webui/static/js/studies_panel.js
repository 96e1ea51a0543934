// The dashboard's "Studies running" panel: each running study (GET /api/studies, the newest
// page) with its progress, linking its page (/studies/N). Hidden while none runs; refreshed
// every 2 s while one does, every 10 s otherwise (a study started elsewhere still shows up).
import { api, el } from "./api.js";

const $ = (id) => document.getElementById(id);
const PAGE = 50; // running studies are among the newest: a study runs until it is done or stopped
let timer = null;

function pctOf(n, total) {
  return `${total ? Math.round((100 * n) / total) : 0}%`;
}

function studyLine(s) {
  const p = s.progress;
  const failed = p.failed ? `, ${p.failed} failed` : "";
  return el("li", { dataset: { studyId: String(s.id) } },
    el("a", { href: `/studies/${s.id}` }, `#${s.id} ${s.name}`),
    el("div", { class: "progress mini", title: `${p.done} done, ${p.failed} failed of ${p.total}` },
      el("div", { class: "bar-done", style: `width: ${pctOf(p.done, p.total)}` }),
      el("div", { class: "bar-failed", style: `width: ${pctOf(p.failed, p.total)}` })),
    el("span", { class: "muted small study-count" }, `${p.done + p.failed} of ${p.total} runs${failed}`));
}

async function refresh() {
  clearTimeout(timer);
  let running = [];
  try {
    const page = await api(`/api/studies?limit=${PAGE}`);
    running = page.items.filter((s) => s.status === "running");
    $("studies-live-list").replaceChildren(...running.map(studyLine));
    $("studies-live").hidden = running.length === 0;
  } catch { /* the runs table says when the server is away; try again later */ }
  timer = setTimeout(refresh, running.length ? 2000 : 10000);
}

export function initStudiesPanel() {
  refresh();
}
