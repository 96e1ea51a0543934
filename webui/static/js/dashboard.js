// Dashboard: the start / e-stop panel (the operator token, the start form with the server's
// run-input limits) beside the runs table (runs_table.js) and the studies running (studies_panel.js).
import { CONFIG, api, checkToken, el, errorText, getToken, rollText, setToken, showMsg } from "./api.js";
import { lapsText } from "./laps.js";
import { initRunsTable, refreshRuns, restoreFilters } from "./runs_table.js";
import { initStudiesPanel } from "./studies_panel.js";

const $ = (id) => document.getElementById(id);

function tokenState() {
  const has = Boolean(getToken());
  $("token-state").textContent = has ? "token saved in this browser" : "no token saved: starting and stopping runs needs it";
  $("token-state").className = has ? "ok-text" : "muted";
  $("token").placeholder = has ? "•••••••• (saved)" : "needed to start and stop runs";
}

// The tracks for the start form and the runs table's track filter.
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
    showMsg($("control-msg"), `Run ${run.id} queued: ${rollText(run.roll)}, ${run.plant}, ${lapsText(run.laps_requested)}.`, "ok");
    refreshRuns({ redraw: true });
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
  refreshRuns();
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
  $("f-plant").replaceChildren(...CONFIG.plants.map((p) => el("option", { value: p }, p)));
  loadLimits();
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
  initRunsTable();
  initStudiesPanel();
  loadTracks().then(() => restoreFilters());
}

init();
