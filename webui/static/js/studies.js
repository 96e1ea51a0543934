// Studies: the list (GET /api/studies, a page at a time, newest first) with each study's
// progress, and a form that starts one from a TOML spec (POST /api/studies, operator token).
import { api, badge, el, errorText, getToken, setToken, showMsg, when } from "./api.js";

const $ = (id) => document.getElementById(id);
const LIMIT = 20;
let offset = 0;
let timer = null;

function progressBar(p) {
  const pctOf = (n) => `${p.total ? (100 * n) / p.total : 0}%`;
  return el("div", { class: "progress mini", title: `${p.done} done, ${p.failed} failed of ${p.total}` },
    el("div", { class: "bar-done", style: `width: ${pctOf(p.done)}` }), el("div", { class: "bar-failed", style: `width: ${pctOf(p.failed)}` }));
}

function row(s) {
  const p = s.progress;
  return el("tr", { dataset: { studyId: String(s.id), status: s.status } },
    el("td", {}, el("a", { href: `/studies/${s.id}` }, `#${s.id}`)),
    el("td", {}, el("a", { href: `/studies/${s.id}` }, s.name)),
    el("td", {}, badge(s.status)),
    el("td", {}, progressBar(p)),
    el("td", { class: "num" }, String(p.done)), el("td", { class: "num" }, String(p.failed)), el("td", { class: "num" }, String(p.total)),
    el("td", {}, ((s.spec && s.spec.plants) || []).join(", ")),
    el("td", { class: "small" }, s.axes.join(", ") || "–"),
    el("td", { class: "small" }, when(s.created_at)));
}

async function refresh() {
  clearTimeout(timer);
  let page = null;
  try {
    page = await api(`/api/studies?limit=${LIMIT}&offset=${offset}`);
    $("studies-body").replaceChildren(...page.items.map(row));
    $("studies-empty").hidden = page.total > 0;
    $("studies-table").classList.toggle("is-empty", page.items.length === 0);
    $("studies-count").textContent = page.total ? `${offset + 1}–${offset + page.items.length} of ${page.total}` : "";
    $("prev-page").disabled = offset === 0;
    $("next-page").disabled = offset + LIMIT >= page.total;
    showMsg($("studies-msg"), "");
  } catch (err) {
    showMsg($("studies-msg"), `Could not load the studies: ${errorText(err)}`);
  }
  document.body.dataset.ready = "true";
  const live = page && page.items.some((s) => s.status === "running");
  timer = setTimeout(refresh, live ? 2000 : 10000);
}

async function start(e) {
  e.preventDefault();
  const typed = $("token").value.trim();
  if (typed) { setToken(typed); $("token").value = ""; }
  const btn = $("study-start");
  btn.disabled = true;
  try {
    const st = await api("/api/studies", { method: "POST", raw: $("study-spec").value, contentType: "application/toml", auth: true });
    showMsg($("study-form-msg"), `Study ${st.id} (${st.name}) started: ${st.progress.total} runs.`, "ok");
    location.href = `/studies/${st.id}`;
  } catch (err) {
    showMsg($("study-form-msg"), `Could not start the study: ${errorText(err)}`);
  } finally {
    btn.disabled = false;
  }
}

$("token").placeholder = getToken() ? "•••••••• (saved)" : "needed to start a study";
$("study-form").addEventListener("submit", start);
$("prev-page").addEventListener("click", () => { offset = Math.max(0, offset - LIMIT); refresh(); });
$("next-page").addEventListener("click", () => { offset += LIMIT; refresh(); });
refresh();
