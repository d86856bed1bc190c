// Individual page: objectives, constraints, metrics (fast, from the API), then the plots and the
// replay, which the server computes by re-running the rollout on first request and caches.
import {
  LEG_COLORS, PLOT_CONFIG, api, axis, badge, el, fmt, layout, loadCatalogue, metricUnit, objectiveAxis, pathParts,
  problemInfo, setupHeader, showMessage,
} from "./common.js";

const [, jobPart, , genPart, indexPart] = pathParts();
const jobId = Number(jobPart), gen = Number(genPart), index = Number(indexPart);
const base = `/api/jobs/${jobId}/individuals/${gen}/${index}`;
const Plotly = window.Plotly;
let report = null;
let jobInfo = null;

// The motor force limit the job simulated with (its frozen sim settings), in N·m; null if unknown.
function forceLimit() {
  const sim = jobInfo && jobInfo.problem_settings && jobInfo.problem_settings.sim;
  return sim && Number.isFinite(sim.force_limit) ? sim.force_limit : null;
}

function kvRows(table, rows) {
  table.replaceChildren(...rows.map(([k, v, extra]) => el("tr", {}, el("td", {}, k), el("td", { class: "num" }, v), el("td", {}, extra ?? ""))));
}

function renderIndividual(ind, job) {
  document.title = `catgait · job ${jobId} · ${gen}/${index}`;
  document.getElementById("ind-title").textContent = `Individual ${gen}/${index}`;
  const badges = [badge(ind.status)];
  if (ind.feasible !== null) badges.push(" ", el("span", { class: `badge ${ind.feasible ? "ok" : "bad"}` }, ind.feasible ? "feasible" : "infeasible"));
  document.getElementById("ind-badges").replaceChildren(...badges);
  document.getElementById("ind-sub").textContent = `job #${jobId}${job ? ` · ${job.problem}` : ""} · evaluated in ${fmt(ind.duration_s, 3)} s` +
    (ind.worker ? ` on ${ind.worker}` : "");
  for (const id of ["back-link", "nav-job"]) document.getElementById(id).href = `/jobs/${jobId}`;
  document.getElementById("nav-job").textContent = `Job #${jobId}`;

  const obj = ind.objectives || {};
  const problem = job ? job.problem : "";
  kvRows(document.getElementById("objectives-table"), Object.entries(obj).map(([k, v]) => {
    const shown = objectiveAxis(problem, k);
    const info = problemInfo(problem).objectives.find((o) => o.name === k);
    return [
      info ? info.stored_title : k,
      fmt(v, 6),
      info && info.display_sign !== 1 ? el("span", { class: "muted small" }, `${shown.title}: ${fmt(shown.map(v) || 0, 4)}`) : "",
    ];
  }));
  const con = ind.constraints || {};
  const meaning = (k) => (problemInfo(problem).constraints.find((c) => c.name === k) || {}).meaning;
  kvRows(document.getElementById("constraints-table"), Object.entries(con).map(([k, v]) => [
    el("span", { title: meaning(k) || "" }, k), fmt(v, 4), el("span", { class: `badge ${v <= 0 ? "ok" : "violated"}` }, v <= 0 ? "ok" : "violated"),
  ]));
  if (!Object.keys(con).length) kvRows(document.getElementById("constraints-table"), [["(none)", "", ""]]);
  const metrics = Object.entries(ind.metrics || {}).sort(([a], [b]) => a.localeCompare(b));
  const rows = metrics.map(([k, v]) => [
    `${k}${metricUnit(problem, k) ? ` (${metricUnit(problem, k)})` : ""}`, typeof v === "object" && v !== null ? JSON.stringify(v) : fmt(v, 4), "",
  ]);
  if (!rows.length) rows.push(["(none)", "", ""]);
  const half = Math.ceil(rows.length / 2);
  const tables = [rows.slice(0, half), rows.slice(half)].map((part) => {
    const t = el("table", { class: "kv" });
    kvRows(t, part);
    return t;
  });
  document.getElementById("metrics-table").replaceChildren(...tables);
  if (ind.error) showMessage("ind-error", "error", `Evaluation error: ${ind.error.split("\n")[0]}`);
}

async function renderGenome(ind) {
  const note = document.getElementById("genome-note");
  if (!ind.genome) {
    note.textContent = ind.genome_note || "not retained";
    return;
  }
  const link = document.getElementById("genome-download");
  link.href = `${base}/genome.json`;
  link.setAttribute("download", `catgait-job${jobId}-gen${gen}-ind${index}.json`);
  link.classList.remove("hidden");
  const doc = await api(`${base}/genome.json`);
  const pairs = doc.variables ? Object.entries(doc.variables) : doc.x.map((v, i) => [`x[${i}]`, v]);
  note.textContent = `${pairs.length} values, full float64 precision — the downloaded file works with \`catgait evaluate --genome\``;
  kvRows(document.getElementById("genome-table"), pairs.map(([k, v]) => [k, String(v), ""]));
}

function gaitPlot() {
  const ff = report.footfalls;
  const LEGS = report.gait.legs; // the rover's leg order, as the API reports it
  // numeric rows (FL on top) so that a leg without any stance still has its row
  const row = (leg) => LEGS.length - 1 - LEGS.indexOf(leg);
  const traces = LEGS.map((leg) => {
    const iv = ff[leg] || [];
    return {
      type: "bar", orientation: "h", name: leg, y: iv.map(() => row(leg)), base: iv.map((p) => p[0]), x: iv.map((p) => p[1] - p[0]),
      marker: { color: LEG_COLORS[leg] }, width: 0.6,
      hovertemplate: `${leg} stance %{base:.3f}–%{customdata:.3f} s<extra></extra>`, customdata: iv.map((p) => p[1]),
    };
  });
  const warm = Math.min(1.0, report.duration || 0);
  const m = (report.evaluation && report.evaluation.metrics) || {};
  const fell = m.fell && m.fall_time != null ? [{ type: "line", xref: "x", yref: "paper", x0: m.fall_time, x1: m.fall_time,
    y0: 0, y1: 1, line: { color: "#c53030", width: 2, dash: "dot" } }] : [];
  const fellNote = fell.length ? [{ x: m.fall_time, y: 0.02, xref: "x", yref: "paper", yanchor: "bottom", xanchor: "right", bgcolor: "rgba(255,255,255,0.85)",
    text: `fell: ${m.fall_reason || "fall"}`, showarrow: false, font: { size: 10, color: "#c53030" } }] : [];
  Plotly.react("gait-plot", traces, layout({
    barmode: "overlay", showlegend: false, margin: { l: 44, r: 16, t: 24, b: 46 },
    xaxis: axis("Time (s)", { range: [0, report.duration] }),
    yaxis: axis("", { tickvals: LEGS.map(row), ticktext: LEGS, range: [-0.5, LEGS.length - 0.5], zeroline: false }),
    shapes: (warm > 0 ? [{ type: "rect", xref: "x", yref: "paper", x0: 0, x1: warm, y0: 0, y1: 1, fillcolor: "#8894a8", opacity: 0.12, layer: "below", line: { width: 0 } }] : []).concat(fell),
    annotations: (warm > 0 ? [{ x: warm / 2, y: 1, xref: "x", yref: "paper", yanchor: "bottom", text: "warm-up (not in realised figures)", showarrow: false, font: { size: 10, color: "#657086" } }] : []).concat(fellNote),
  }), PLOT_CONFIG);
  const g = report.gait;
  const head = el("tr", {}, el("th", {}, ""), ...LEGS.map((l) => el("th", { class: "num" }, l)));
  const line = (label, key, part, digits) => el("tr", {}, el("td", {}, label),
    ...LEGS.map((l) => el("td", { class: "num" }, fmt(g[key][l][part], digits))));
  document.getElementById("gait-table").replaceChildren(
    el("thead", {}, head),
    el("tbody", {},
      line("duty factor, planned", "duty", "planned", 3), line("duty factor, realised", "duty", "realised", 3),
      line("phase offset (cycles), planned", "phase", "planned", 3), line("phase offset (cycles), realised", "phase", "realised", 3)),
  );
  const period = g.period ? ` · realised stride period ${fmt(g.period, 3)} s (${fmt(g.stride_frequency, 3)} Hz)` : " · stride period not detected";
  document.getElementById("gait-table").append(el("caption", { class: "muted small", style: "caption-side:bottom;text-align:left;padding-top:6px" },
    `Phase offsets are touchdown times relative to FL${period}.`));
}

function torquePlot() {
  const leg = document.getElementById("torque-leg").value;
  const cyc = report.torque_cycles.find((c) => c.leg === leg);
  const colors = ["#2f6fdf", "#e07b24", "#2aa36b"];
  const traces = Object.entries(cyc.joints).map(([name, tau], k) => ({
    type: "scatter", mode: "lines", name: name.split("_")[1], x: cyc.t_after_pep, y: tau, line: { color: colors[k], width: 1.8 },
    hovertemplate: `${name} %{y:.3f} N·m at %{x:.3f} s<extra></extra>`,
  }));
  // one cycle after the first lift-off past the warm-up; the whole trial when no cycle was detected
  const xTitle = report.gait.period ? "Time after PEP (s)" : "Time from start (s) — no full cycle detected, whole trial";
  const lim = forceLimit();
  const shapes = lim === null ? [] : [lim, -lim].map((y) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y,
    line: { color: "#c53030", width: 1.5, dash: "dash" } }));
  const notes = lim === null ? [] : [{ xref: "paper", x: 1, y: lim, xanchor: "right", yanchor: "bottom", showarrow: false,
    text: `motor force limit ±${fmt(lim, 3)} N·m`, font: { size: 10, color: "#c53030" } }];
  const peak = Math.max(0, ...Object.values(cyc.joints).flat().map((v) => Math.abs(v || 0)));
  const span = Math.max(peak, lim || 0) * 1.1 || 1;
  Plotly.react("torque-plot", traces, layout({
    xaxis: axis(xTitle), yaxis: axis(`${leg} joint torque (N·m)`, { range: [-span, span] }), uirevision: "torque",
    shapes, annotations: notes,
  }), PLOT_CONFIG);
  document.getElementById("torque-plot").dataset.forceLimit = lim === null ? "" : String(lim);
}

function speedPlot() {
  const s = report.speed;
  Plotly.react("speed-plot", [
    { type: "scatter", mode: "lines", name: "achieved", x: s.t, y: s.v, line: { color: "#2f6fdf", width: 1.8 } },
    { type: "scatter", mode: "lines", name: "target", x: s.t, y: s.target, line: { color: "#c0392b", width: 1.6, dash: "dash" } },
  ], layout({ xaxis: axis("Time (s)"), yaxis: axis("Forward body speed (m/s)") }), PLOT_CONFIG);
}

async function loadAnalysis() {
  try {
    report = await api(`${base}/analysis`);
  } catch (err) {
    showMessage("analysis-msg", "error", `No plots: ${err.message}`);
    document.getElementById("sim-cards").classList.add("hidden");
    return;
  }
  if (!report.simulated) {
    const why = report.reason || "the trajectory is unreachable, so it was not simulated";
    showMessage("analysis-msg", "info", `Nothing to plot or replay: ${why}. Objectives and genome only.`);
    document.getElementById("sim-cards").classList.add("hidden");
    return;
  }
  const repro = report.reproduced === undefined ? "" :
    report.reproduced ? " The re-run reproduced the stored objectives bit for bit." : " Warning: the re-run did NOT reproduce the stored objectives.";
  showMessage("analysis-msg", report.reproduced === false ? "error" : "ok",
    `Re-ran ${fmt(report.duration, 3)} s of simulation.${repro}`);
  gaitPlot();
  torquePlot();
  speedPlot();
  document.body.setAttribute("data-plots", "1");
}

function loadReplay() {
  const img = document.getElementById("replay-img");
  img.addEventListener("load", () => {
    document.getElementById("replay-msg").classList.add("hidden");
    img.classList.remove("hidden");
    const dl = document.getElementById("replay-download");
    dl.href = img.src;
    dl.setAttribute("download", `catgait-job${jobId}-gen${gen}-ind${index}.gif`);
    dl.classList.remove("hidden");
    img.dataset.loaded = "1";
  });
  img.addEventListener("error", async () => {
    let why = "the replay could not be rendered";
    try {
      await api(`${base}/replay.gif`);
    } catch (err) {
      why = err.message;
    }
    showMessage("replay-msg", "info", `No replay: ${why}`);
  });
  img.src = `${base}/replay.gif`;
}

async function main() {
  setupHeader();
  document.getElementById("torque-leg").addEventListener("change", () => report && torquePlot());
  let ind, job;
  try {
    [ind, job] = await Promise.all([api(base), api(`/api/jobs/${jobId}`)]);
    await loadCatalogue(job.problem);
  } catch (err) {
    showMessage("ind-error", "error", `Cannot load individual ${gen}/${index} of job ${jobId}: ${err.message}`);
    document.getElementById("analysis-msg").classList.add("hidden");
    document.getElementById("sim-cards").classList.add("hidden");
    return;
  }
  jobInfo = job;
  renderIndividual(ind, job);
  document.body.setAttribute("data-ready", "1");
  renderGenome(ind).catch((err) => (document.getElementById("genome-note").textContent = err.message));
  if (ind.status !== "done") {
    showMessage("analysis-msg", "info", `This individual is ${ind.status}: nothing to plot.`);
    document.getElementById("sim-cards").classList.add("hidden");
    return;
  }
  if (!ind.genome) {
    showMessage("analysis-msg", "info", `No plots or replay: ${ind.genome_note || "the genome was not retained"}.`);
    document.getElementById("sim-cards").classList.add("hidden");
    return;
  }
  // an unreachable trajectory was never simulated (metrics say so): no replay to ask for
  const rollout = ["fixed-speed", "cpg-gru"].includes(job.problem) && (ind.metrics || {}).simulated !== false;
  if (rollout) loadReplay();
  else document.getElementById("replay-msg").textContent = "No replay: this genome was not simulated.";
  await loadAnalysis();
}

main();
