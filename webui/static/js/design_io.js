// The track designer's traffic with the server beyond the check: saving (POST, or PUT with the
// track service's new-version rule), importing and exporting files (the server parses and
// writes them: POST /api/tracks/import, /api/tracks/export.{json,csv}), and the raceline of
// the saved track as a job with its progress (POST /api/tracks/{id}/raceline, GET /api/jobs/{id}).

import { api, checkToken, el, errorText, getToken, setToken, showMsg } from "./api.js";
import { docFromTrack, trackBody } from "./design_model.js";

const $ = (id) => document.getElementById(id);
const POLL_MS = 250;

// ctx: {state, bodyKey, replaceDoc, render} of the page (track_designer.js).
export function wireIO(ctx) {
  const S = ctx.state;
  const saveMsg = $("save-msg");
  const fileMsg = $("file-msg");
  const tokenField = $("token");
  const placeholder = () => { tokenField.placeholder = getToken() ? "•••••••• (saved)" : "needed to save"; };
  placeholder();

  // A typed token is checked with the server before it is kept (as the dashboard does).
  async function takeToken() {
    const typed = tokenField.value.trim();
    if (!typed) return true;
    const bad = await checkToken(typed);
    if (bad) { showMsg(saveMsg, bad); return false; }
    setToken(typed);
    tokenField.value = "";
    placeholder();
    return true;
  }

  async function save(asNew) {
    if (!(await takeToken())) return;
    const body = trackBody(S.doc);
    const key = JSON.stringify(body);
    const was = S.id;
    showMsg(saveMsg, "saving…", "info");
    try {
      const row = was !== null && !asNew
        ? await api(`/api/tracks/${was}`, { method: "PUT", body, auth: true })
        : await api("/api/tracks", { method: "POST", body, auth: true });
      S.id = row.id;
      S.doc.name = row.name; // a new version is named "<name> (vN)"
      S.savedKey = row.name === body.name ? key : ctx.bodyKey();
      window.history.replaceState(null, "", `/tracks/design?id=${row.id}`);
      showMsg(saveMsg, row.new_version
        ? `Track ${was} has runs, so it stays as it was: saved as a new version, track ${row.id} "${row.name}".`
        : `Saved: track ${row.id} "${row.name}".`, "ok");
    } catch (err) {
      showMsg(saveMsg, errorText(err));
    }
    ctx.render();
  }

  async function raceline() {
    if (!(await takeToken())) return;
    const id = S.id;
    const key = S.savedKey;
    const bar = $("raceline-bar");
    const text = $("raceline-text");
    S.jobBusy = true;
    $("raceline").disabled = true;
    bar.hidden = false;
    bar.value = 0;
    try {
      const { job_id: job } = await api(`/api/tracks/${id}/raceline`, { method: "POST", auth: true });
      for (;;) {
        const j = await api(`/api/jobs/${job}`);
        bar.value = j.progress;
        text.textContent = `${Math.round(100 * j.progress)} %: ${j.message || j.status}`;
        if (j.status === "failed") throw new Error(j.error || "the raceline job failed");
        if (j.status === "done") break;
        await new Promise((resolve) => setTimeout(resolve, POLL_MS));
      }
      await showRaceline(id, key);
    } catch (err) {
      text.textContent = "";
      showMsg(saveMsg, `Raceline: ${errorText(err)}`);
    }
    S.jobBusy = false;
    ctx.render();
  }

  async function showRaceline(id = S.id, key = S.savedKey) {
    try {
      const rl = await api(`/api/tracks/${id}/raceline`);
      S.raceline = rl.x.map((x, i) => [x, rl.y[i]]);
      S.racelineKey = key;
      $("raceline-text").textContent = `raceline: lap ${rl.lap_time_s.toFixed(3)} s over ${rl.length_m.toFixed(2)} m`
        + (rl.v ? `, ${Math.min(...rl.v).toFixed(2)} to ${Math.max(...rl.v).toFixed(2)} m/s` : "");
    } catch (err) {
      showMsg(saveMsg, err.status === 404 ? `Track ${id} has no raceline yet: compute it.` : `Raceline: ${errorText(err)}`,
        err.status === 404 ? "info" : "error");
    }
    ctx.render();
  }

  async function importFile(file) {
    const fmt = /\.csv$/i.test(file.name) ? "csv" : "json";
    const stem = file.name.replace(/\.[^.]*$/, "");
    try {
      const text = await file.text();
      const got = await api(`/api/tracks/import?format=${fmt}&name=${encodeURIComponent(stem)}`,
        { method: "POST", raw: text, contentType: fmt === "csv" ? "text/csv" : "text/plain" });
      ctx.replaceDoc(docFromTrack(got.name, got.data));
      showMsg(fileMsg, `Imported ${file.name} (${got.note}); not saved yet.`, "info");
    } catch (err) {
      showMsg(fileMsg, `${file.name}: ${errorText(err)}`);
    }
  }

  async function exportAs(fmt) {
    let resp;
    try {
      resp = await fetch(`/api/tracks/export.${fmt}`, { method: "POST", headers: { "Content-Type": "application/json" },
        body: JSON.stringify(trackBody(S.doc)) });
    } catch (err) {
      showMsg(fileMsg, `The server cannot be reached (${err.message}).`);
      return;
    }
    if (!resp.ok) {
      let detail = `${resp.status} ${resp.statusText}`;
      try { detail = (await resp.json()).detail || detail; } catch { /* not JSON */ }
      showMsg(fileMsg, `Export: ${detail}`);
      return;
    }
    const name = (/filename="([^"]+)"/.exec(resp.headers.get("Content-Disposition") || "") || [])[1] || `track.${fmt}`;
    const url = URL.createObjectURL(await resp.blob());
    const link = el("a", { href: url, download: name, hidden: true });
    document.body.append(link);
    link.click();
    link.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10_000);
    showMsg(fileMsg, `Exported ${name}.`, "ok");
  }

  $("save").addEventListener("click", () => save(false));
  $("save-new").addEventListener("click", () => save(true));
  $("raceline").addEventListener("click", raceline);
  $("raceline-show").addEventListener("click", () => showRaceline());
  $("import-file").addEventListener("change", (e) => {
    const file = e.target.files && e.target.files[0];
    e.target.value = "";
    if (file) importFile(file);
  });
  $("export-json").addEventListener("click", () => exportAs("json"));
  $("export-csv").addEventListener("click", () => exportAs("csv"));
}
