// Where a live run's long work is: its stage (GET /api/runs/{id} live.stage, and the live
// socket's status messages; controller/run_process/stage.py) in words, with a bar where a share
// of it is known. Used by the runs table's rows and the run page.
import { el } from "./api.js";

const pct = (f) => `${Math.round(100 * f)} %`;

export function stageText(stage) {
  if (!stage) return "";
  const share = typeof stage.fraction === "number" ? ` ${pct(stage.fraction)}` : "";
  if (stage.name === "raceline") return `planning the raceline${share}`;
  if (stage.name === "mpc_build") return "building the plant and the MPC";
  if (stage.name === "out_lap") return `out-lap${share}`;
  if (stage.name === "lap") return `lap ${stage.k} of ${stage.n}${share ? `,${share}` : ""}`;
  return stage.name;
}

// {node}: the words and a mini bar (the bar only where the share is known), with the stage's
// name and share in data attributes (tests and styles read them).
export function stageLine(stage) {
  const known = typeof stage.fraction === "number";
  const title = stage.detail ? `${stageText(stage)}: ${stage.detail}` : stageText(stage);
  return el("div", { class: "stage small", title, dataset: { stage: stage.name, fraction: known ? String(stage.fraction) : "" } },
    el("span", { class: "stage-text" }, stageText(stage)),
    known ? el("div", { class: "progress mini" }, el("div", { class: "bar-done", style: `width: ${Math.round(100 * stage.fraction)}%` })) : null);
}
