// Compare page: two or more individuals of one job side by side (?ind=g/i,g/i): objectives,
// constraints and key metrics in one table; speed and torque traces overlaid; gait diagrams.
import {
  COLORS, LEG_COLORS, PLOT_CONFIG, api, axis, el, fmt, layout, loadCatalogue, metricUnit, objectiveAxis, pathParts,
  problemInfo, setupHeader, showMessage,
} from "./common.js";

const jobId = Number(pathParts()[1]);
const Plotly = window.Plotly;
const keys = (new URLSearchParams(location.search).get("ind") || "").split(",").map((k) => k.trim()).filter((k) => /^\d+\/\d+$/.test(k));
const items = []; // {key, ind, report}

function table(job) {
  const head = el("tr", {}, el("th", {}, ""), ...items.map((it, k) => el("th", { class: "num", style: `color:${COLORS[k % COLORS.length]}` },
    el("a", { href: `/jobs/${jobId}/individuals/${it.key}` }, it.key))));
  const rows = [];
  const names = Object.keys(items[0].ind.objectives || {});
  for (const n of names) {
    const ax = objectiveAxis(job.problem, n);
    rows.push([ax.title, items.map((it) => fmt(ax.map((it.ind.objectives || {})[n]), 5))]);
  }
  for (const c of Object.keys(items[0].ind.constraints || {})) rows.push([`${c} (≤ 0 feasible)`, items.map((it) => fmt((it.ind.constraints || {})[c], 4))]);
  rows.push(["feasible", items.map((it) => fmt(it.ind.feasible))]);
  const metricNames = [...new Set(items.flatMap((it) => Object.keys(it.ind.metrics || {})))].sort()
    .filter((m) => items.some((it) => typeof (it.ind.metrics || {})[m] !== "object"));
  for (const m of metricNames) {
    const u = metricUnit(job.problem, m);
    rows.push([`${m}${u ? ` (${u})` : ""}`, items.map((it) => fmt((it.ind.metrics || {})[m], 4))]);
  }
  document.getElementById("cmp-table").replaceChildren(el("thead", {}, head),
    el("tbody", {}, ...rows.map(([label, vals]) => el("tr", {}, el("td", {}, label), ...vals.map((v) => el("td", { class: "num" }, v))))));
}

function simulated() {
  return items.filter((it) => it.report && it.report.simulated);
}

function speedPlot() {
  const traces = [];
  simulated().forEach((it) => {
    const k = items.indexOf(it);
    traces.push({ type: "scatter", mode: "lines", name: it.key, x: it.report.speed.t, y: it.report.speed.v, line: { color: COLORS[k % COLORS.length], width: 1.6 } });
  });
  const first = simulated()[0];
  if (first) traces.push({ type: "scatter", mode: "lines", name: "target", x: first.report.speed.t, y: first.report.speed.target, line: { color: "#1d2330", width: 1.2, dash: "dash" } });
  Plotly.react("cmp-speed", traces, layout({ xaxis: axis("Time (s)"), yaxis: axis("Forward body speed (m/s)") }), PLOT_CONFIG);
  document.getElementById("cmp-speed").dataset.traces = String(traces.length);
}

function torquePlot() {
  const leg = document.getElementById("cmp-leg").value;
  const j = Number(document.getElementById("cmp-joint").value);
  const traces = simulated().map((it) => {
    const cyc = it.report.torque_cycles.find((c) => c.leg === leg);
    const [name, tau] = Object.entries(cyc.joints)[j];
    return { type: "scatter", mode: "lines", name: `${it.key} ${name}`, x: cyc.t_after_pep, y: tau,
      line: { color: COLORS[items.indexOf(it) % COLORS.length], width: 1.6 } };
  });
  Plotly.react("cmp-torque", traces, layout({ xaxis: axis("Time after PEP (s)"), yaxis: axis(`${leg} joint torque (N·m)`) }), PLOT_CONFIG);
  document.getElementById("cmp-torque").dataset.traces = String(traces.length);
}

function gaitPlots() {
  const box = document.getElementById("cmp-gaits");
  box.replaceChildren(...simulated().map((it) => el("div", {}, el("div", { class: "small", style: `color:${COLORS[items.indexOf(it) % COLORS.length]}` }, it.key),
    el("div", { class: "plot short", id: `gait-${it.key.replace("/", "-")}` }))));
  for (const it of simulated()) {
    const LEGS = it.report.gait.legs; // the rover's leg order, as the API reports it
    const row = (leg) => LEGS.length - 1 - LEGS.indexOf(leg);
    const traces = LEGS.map((leg) => {
      const iv = it.report.footfalls[leg] || [];
      return { type: "bar", orientation: "h", name: leg, y: iv.map(() => row(leg)), base: iv.map((p) => p[0]), x: iv.map((p) => p[1] - p[0]),
        marker: { color: LEG_COLORS[leg] }, width: 0.6, hovertemplate: `${leg} %{base:.3f} s<extra></extra>` };
    });
    Plotly.react(`gait-${it.key.replace("/", "-")}`, traces, layout({ barmode: "overlay", showlegend: false, margin: { l: 40, r: 10, t: 10, b: 40 },
      xaxis: axis("Time (s)", { range: [0, it.report.duration] }),
      yaxis: axis("", { tickvals: LEGS.map(row), ticktext: LEGS, range: [-0.5, LEGS.length - 0.5], zeroline: false }) }), PLOT_CONFIG);
  }
  box.dataset.plots = String(simulated().length);
}

async function main() {
  setupHeader();
  document.getElementById("nav-job").href = `/jobs/${jobId}`;
  document.getElementById("nav-job").textContent = `Job #${jobId}`;
  if (keys.length < 2) {
    showMessage("cmp-error", "error", "Give two or more individuals: ?ind=GEN/INDEX,GEN/INDEX (tick them in the job page's table).");
    document.getElementById("cmp-msg").classList.add("hidden");
    return;
  }
  let job;
  try {
    job = await api(`/api/jobs/${jobId}`);
    await loadCatalogue(job.problem);
    for (const key of keys) items.push({ key, ind: await api(`/api/jobs/${jobId}/individuals/${key}`), report: null });
  } catch (err) {
    showMessage("cmp-error", "error", `Cannot load: ${err.message}`);
    document.getElementById("cmp-msg").classList.add("hidden");
    return;
  }
  document.title = `catgait · job ${jobId} · compare ${keys.join(", ")}`;
  document.getElementById("cmp-title").textContent = `Compare ${items.length} individuals`;
  document.getElementById("cmp-sub").textContent = `job #${jobId} · ${job.problem}`;
  table(job);
  document.body.setAttribute("data-ready", "1");
  if (!problemInfo(job.problem).rollout) {
    showMessage("cmp-msg", "info", "This problem has no rollout: nothing to plot.");
    document.getElementById("cmp-plots").classList.add("hidden");
    return;
  }
  const skipped = [];
  for (const it of items) { // one at a time: the server re-runs one rollout at a time anyway
    if (it.ind.status !== "done" || !it.ind.genome || (it.ind.metrics || {}).simulated === false) { skipped.push(it.key); continue; }
    try {
      it.report = await api(`/api/jobs/${jobId}/individuals/${it.key}/analysis`);
    } catch (err) {
      skipped.push(`${it.key} (${err.message})`);
    }
  }
  showMessage("cmp-msg", skipped.length ? "info" : "ok", skipped.length
    ? `Plotted ${simulated().length} of ${items.length}; not simulated or not available: ${skipped.join(", ")}.`
    : `Plotted all ${items.length} (re-run rollouts, reproduced bit for bit: ${items.every((it) => it.report.reproduced) ? "yes" : "no"}).`);
  speedPlot();
  torquePlot();
  gaitPlots();
  document.body.setAttribute("data-plots", "1");
}

document.getElementById("cmp-leg").addEventListener("change", () => simulated().length && torquePlot());
document.getElementById("cmp-joint").addEventListener("change", () => simulated().length && torquePlot());
main();
