// Shared helpers of the dashboard pages: the API client, the operator token, formatting, DOM.

export const CONFIG = JSON.parse(document.getElementById("rollrace-config").textContent);
export const TERMINAL = CONFIG.terminal_statuses;
export const LIVE = CONFIG.live_statuses;
const TOKEN_KEY = "rollrace.operatorToken";

export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

export function getToken() {
  try { return localStorage.getItem(TOKEN_KEY) || ""; } catch { return ""; }
}

export function setToken(token) {
  try {
    if (token) localStorage.setItem(TOKEN_KEY, token);
    else localStorage.removeItem(TOKEN_KEY);
  } catch { /* storage disabled: the token lasts for this page only */ }
}

function detailText(detail) {
  if (typeof detail === "string") return detail;
  if (Array.isArray(detail)) return detail.map((d) => d.msg || JSON.stringify(d)).join("; ");
  return detail ? JSON.stringify(detail) : "";
}

// Where the operator finds the token (GET /api/operator: set by environment, or printed at
// start-up), asked once per page.
let hintText = null;
export async function tokenHint() {
  if (hintText === null) {
    try { hintText = (await (await fetch("/api/operator")).json()).hint; } catch { hintText = null; }
  }
  return hintText || "it is printed when the server starts, or set by ROLLRACE_OPERATOR_TOKEN";
}

// Whether `token` is the server's operator token (POST /api/operator/check): null when it is,
// else the message to show. A page saves a token only after this.
export async function checkToken(token) {
  let resp;
  try {
    resp = await fetch("/api/operator/check", { method: "POST", headers: { Authorization: `Bearer ${token}` } });
  } catch (err) {
    return `The server cannot be reached (${err.message}); the token was not checked.`;
  }
  if (resp.ok) return null;
  if (resp.status === 401) return `That is not this server's operator token: ${await tokenHint()}.`;
  return `The token could not be checked (HTTP ${resp.status}).`;
}

// fetch() as JSON; any failure becomes an ApiError with a message a person can read.
// `body` goes as JSON; `raw` (a string) as it is, with `contentType` (a TOML study spec).
// `auth`: true sends the operator token (none typed: refused here), "optional" sends it if typed.
export async function api(path, { method = "GET", body, raw, contentType = "text/plain", auth = false } = {}) {
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  else if (raw !== undefined) headers["Content-Type"] = contentType;
  if (auth) {
    // "optional": the token goes along when there is one (the e-stop needs none unless the
    // server asks for it, and then its 401 says so).
    const token = getToken();
    if (!token && auth !== "optional") throw new ApiError(401, `Enter the operator token first: ${await tokenHint()}.`);
    if (token) headers.Authorization = `Bearer ${token}`;
  }
  let resp;
  try {
    resp = await fetch(path, { method, headers, body: body === undefined ? raw : JSON.stringify(body) });
  } catch (err) {
    throw new ApiError(0, `The server cannot be reached (${err.message}).`);
  }
  let data = null;
  const text = await resp.text();
  if (text) {
    try { data = JSON.parse(text); } catch { data = null; }
  }
  if (!resp.ok) {
    let msg = detailText(data && data.detail) || `${resp.status} ${resp.statusText}`;
    if (resp.status === 401) msg = `Not authorized: ${msg}. Check the operator token.`;
    throw new ApiError(resp.status, msg);
  }
  return data;
}

// --- formatting -------------------------------------------------------------------------

export function num(x, digits = 3) {
  return x === null || x === undefined || !Number.isFinite(x) ? "–" : x.toFixed(digits);
}

export function pct(x) {
  return x === null || x === undefined || !Number.isFinite(x) ? "–" : `${x > 0 ? "+" : ""}${x.toFixed(1)}%`;
}

// Digits per metric as the paper prints them (as controller.laps._DIGITS).
export function metricDigits(key) {
  return /lap|speed/.test(key) ? 2 : 3;
}

export function rollText(roll) {
  return roll === true ? "roll ON" : roll === false ? "roll OFF" : "roll ?";
}

// Two selected runs {roll} as [A, B] for /compare: A the roll ON one when exactly one is, else the first.
export function abPair(two) {
  const on = two.filter((r) => r.roll === true);
  const a = on.length === 1 ? on[0] : two[0];
  return [a, two.find((r) => r !== a)];
}

export function when(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  return Number.isNaN(d.getTime()) ? iso : d.toLocaleString();
}

// --- DOM --------------------------------------------------------------------------------

// el("td", {class: "x", dataset: {key: "a"}}, "text", child) -> element
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (k.startsWith("on") && typeof v === "function") node.addEventListener(k.slice(2), v);
    else if (k in node && typeof v !== "string") node[k] = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

// A numeric table cell carrying the exact API number: data-key (its path in the API's JSON)
// and data-value (String(x) round-trips a double exactly; "null" when the API gave null).
export function numCell(key, value, text) {
  return el("td", { class: "num", dataset: { key, value: value === null || value === undefined ? "null" : String(value) } },
    text);
}

export function badge(status) {
  return el("span", { class: `badge st-${status}` }, status);
}

export function showMsg(node, text, kind = "error") {
  node.textContent = text || "";
  node.className = `msg ${text ? kind : ""}`;
}

export function errorText(err) {
  return err instanceof ApiError ? err.message : `Unexpected error: ${err && err.message ? err.message : err}`;
}

export const RUN_REPORTS = [["html", "HTML"], ["pdf", "PDF"], ["csv", "CSV"], ["parquet", "Parquet"], ["rrd", "rerun .rrd"], ["mcap", "Foxglove .mcap"]];
