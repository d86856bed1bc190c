// Shared by every dashboard page: API calls with the bearer token, formatting, plot defaults.
// Plain ES module, no build step; Plotly is a classic script served locally (window.Plotly).

const TOKEN_KEY = "catgait.apiToken";

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
  }
}

export function token() {
  return localStorage.getItem(TOKEN_KEY) || "";
}

// The token field in the header: stored in localStorage, sent as `Authorization: Bearer` on every call.
export function setupHeader() {
  const input = document.getElementById("api-token");
  if (!input) return;
  input.value = token();
  input.addEventListener("change", () => {
    const v = input.value.trim();
    if (v) localStorage.setItem(TOKEN_KEY, v);
    else localStorage.removeItem(TOKEN_KEY);
  });
}

export async function api(path, { method = "GET", body } = {}) {
  const headers = { Accept: "application/json" };
  const t = token();
  if (t) headers.Authorization = `Bearer ${t}`;
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const resp = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  const text = await resp.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = null;
  }
  if (!resp.ok) {
    let detail = data && data.detail ? data.detail : `${resp.status} ${resp.statusText}`;
    if (typeof detail !== "string") detail = JSON.stringify(detail);
    if (resp.status === 401) detail += " — set the API token in the header";
    throw new ApiError(resp.status, detail);
  }
  return data;
}

export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "style") node.style.cssText = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) {
    if (c === undefined || c === null) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

export function showMessage(target, kind, text) {
  const box = typeof target === "string" ? document.getElementById(target) : target;
  if (!box) return;
  box.className = `msg ${kind}`;
  box.textContent = text;
  box.classList.toggle("hidden", !text);
}

export function fmt(v, digits = 4) {
  if (v === null || v === undefined) return "—";
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (typeof v !== "number") return String(v);
  if (!Number.isFinite(v)) return String(v);
  if (Number.isInteger(v) && Math.abs(v) < 1e9) return v.toLocaleString("en-US");
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e6)) return v.toExponential(digits - 1);
  return Number(v.toPrecision(digits)).toString();
}

export function fmtDuration(s) {
  if (s === null || s === undefined || !Number.isFinite(s)) return "—";
  s = Math.max(0, Math.round(s));
  const d = Math.floor(s / 86400), h = Math.floor((s % 86400) / 3600), m = Math.floor((s % 3600) / 60);
  if (d) return `${d} d ${h} h`;
  if (h) return `${h} h ${m} min`;
  if (m) return `${m} min ${s % 60} s`;
  return `${s} s`;
}

export function fmtTime(epoch) {
  if (!epoch) return "—";
  return new Date(epoch * 1000).toLocaleString(undefined, { dateStyle: "short", timeStyle: "short" });
}

export function badge(status) {
  return el("span", { class: `badge ${status}` }, status);
}

// Generation progress: committed generations (solid) plus the share of the pending one (light).
export function progressBar(job) {
  const total = Math.max(1, job.generations_total);
  const done = Math.min(job.generation, total);
  const pending = job.pending_total ? Math.min(job.pending_done / job.pending_total, 1) : 0;
  const frac = done / total;
  const pendFrac = job.status === "running" && done < total ? pending / total : 0;
  return el(
    "div",
    { class: "progress", title: `${done} of ${total} generations committed` },
    el("div", { class: "bar", style: `width:${(100 * frac).toFixed(2)}%` }),
    el("div", { class: "pending", style: `left:${(100 * frac).toFixed(2)}%;width:${(100 * pendFrac).toFixed(2)}%` }),
    el("div", { class: "label" }, `${(100 * frac).toFixed(frac < 0.1 ? 1 : 0)} %`),
  );
}

// Labels, units, display signs, metric units and the status machine come from the API
// (/api/problems, /api/job-statuses), never from copies here. Load once per page before drawing.
// Pages ask only for the problems they show (building cpg-gru's entry imports PyTorch: seconds).
let catalogue = null;

export async function loadCatalogue(...problemNames) {
  if (!catalogue) {
    const [brief, machine] = await Promise.all([api("/api/problems?brief=true"), api("/api/job-statuses")]);
    catalogue = { problems: new Map(brief.map((p) => [p.name, p])), names: brief.map((p) => p.name), machine, full: new Set() };
  }
  await Promise.all(problemNames.filter((n) => n && !catalogue.full.has(n)).map(async (n) => {
    catalogue.problems.set(n, await api(`/api/problems/${encodeURIComponent(n)}`));
    catalogue.full.add(n);
  }));
  return catalogue;
}

export function problemInfo(problem) {
  const p = (catalogue && catalogue.problems.get(problem)) || { name: problem };
  return { objectives: [], constraints: [], options: [], metric_units: {}, ...p };
}

function objectiveInfo(problem, name) {
  return problemInfo(problem).objectives.find((o) => o.name === name) || { name, axis_title: name, stored_title: `${name} (minimised)`, display_sign: 1, unit: "" };
}

// The shown form of an objective (e.g. forward speed in m/s for a stored, minimised −speed).
export function objectiveAxis(problem, name) {
  const o = objectiveInfo(problem, name);
  return { title: o.axis_title, unit: o.unit, map: (v) => (v === null || v === undefined ? v : o.display_sign * v) };
}

export function objectiveTitle(problem, name) {
  return objectiveInfo(problem, name).stored_title;
}

export function metricUnit(problem, name) {
  return problemInfo(problem).metric_units[name] || "";
}

// Which control buttons a status allows, from the server's status machine.
export function allowedActions(status) {
  const machine = catalogue ? catalogue.machine : { transitions: [] };
  return new Set(machine.transitions.filter((t) => t.from_statuses.includes(status)).map((t) => t.action));
}

export function isTerminal(status) {
  return catalogue ? catalogue.machine.terminal.includes(status) : ["cancelled", "completed", "failed"].includes(status);
}

export const COLORS = ["#2f6fdf", "#e07b24", "#2aa36b", "#c0392b", "#8e5bd6", "#7a8597", "#d4a017", "#1aa6b7"];
export const LEG_COLORS = { FL: "#2f6fdf", FR: "#e07b24", HL: "#2aa36b", HR: "#c0392b" };

export function layout(extra = {}) {
  return {
    margin: { l: 64, r: 16, t: 30, b: 50 },
    font: { family: "system-ui, -apple-system, Segoe UI, Roboto, sans-serif", size: 12, color: "#1d2330" },
    paper_bgcolor: "#fff",
    plot_bgcolor: "#fff",
    hovermode: "closest",
    legend: { orientation: "h", y: 1.02, yanchor: "bottom", x: 1, xanchor: "right" },
    ...extra,
  };
}

export function axis(title, extra = {}) {
  return { title: { text: title, standoff: 6 }, gridcolor: "#eceff4", zerolinecolor: "#cfd5df", automargin: true, ...extra };
}

export const PLOT_CONFIG = { displaylogo: false, responsive: true, modeBarButtonsToRemove: ["lasso2d", "select2d"] };

// Poll while the page is visible; each tick awaits the previous one (no pile-up on a slow server).
export function poll(fn, ms) {
  let stopped = false;
  const tick = async () => {
    if (stopped) return;
    if (!document.hidden) {
      try {
        await fn();
      } catch (err) {
        console.error(err);
      }
    }
    if (!stopped) setTimeout(tick, ms);
  };
  setTimeout(tick, ms);
  return () => {
    stopped = true;
  };
}

export function pathParts() {
  return location.pathname.split("/").filter(Boolean);
}
