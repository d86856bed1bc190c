// Job page: Pareto front per generation (slider, overlays, live), convergence (Fig. 10a/10b),
// hypervolume, and pause/resume/cancel. Asks the server for one generation at a time and for the
// per-generation summaries; never for the whole population history.
import {
  COLORS, PLOT_CONFIG, allowedActions, api, axis, badge, el, fmt, fmtDuration, isTerminal, layout, loadCatalogue,
  objectiveAxis, objectiveTitle, pathParts, poll, progressBar, setupHeader, showMessage,
} from "./common.js";
import { showFig16 } from "./fig16.js";
import { setupTables, showEvaluations, showMembers, showParcoords } from "./job_tables.js";

const jobId = Number(pathParts()[1]);
const Plotly = window.Plotly;
const state = {
  job: null,
  shown: null, // generation on the plot
  pinned: [], // overlaid generations
  fronts: new Map(), // `${kind}:${gen}` -> population (small bounded cache)
  history: [],
  historyMeta: null,
  loading: 0,
};
const slider = document.getElementById("gen-slider");
const follow = document.getElementById("follow-latest");
const showPop = document.getElementById("show-population");
const genInput = document.getElementById("gen-input");

function axes() {
  const names = state.job.objective_names;
  const problem = state.job.problem;
  // thesis Fig. 10c: speed on x, torque on y; otherwise the first two objectives
  if (names.includes("speed") && names.includes("torque")) {
    return [["speed", objectiveAxis(problem, "speed")], ["torque", objectiveAxis(problem, "torque")]];
  }
  return [[names[0], objectiveAxis(problem, names[0])], [names[1] ?? names[0], objectiveAxis(problem, names[1] ?? names[0])]];
}

async function population(gen) {
  const kind = showPop.checked ? "pop" : "front";
  const key = `${kind}:${gen}`;
  if (state.fronts.has(key)) return state.fronts.get(key);
  // the scatter needs objectives, ranks and origins only: a thesis-sized population's genomes are 46 MB
  const url = kind === "pop" ? `/api/jobs/${jobId}/generations/${gen}?genomes=false`
    : `/api/jobs/${jobId}/pareto?generation=${gen}&genomes=false`;
  const data = await api(url);
  state.fronts.set(key, data);
  while (state.fronts.size > 60) state.fronts.delete(state.fronts.keys().next().value);
  return data;
}

function trace(pop, { name, color, current }) {
  const [[xName, xAx], [yName, yAx]] = axes();
  const xi = pop.objective_names.indexOf(xName), yi = pop.objective_names.indexOf(yName);
  const x = [], y = [], custom = [], text = [], symbols = [], colors = [];
  pop.objectives.forEach((f, k) => {
    x.push(xAx.map(f[xi]));
    y.push(yAx.map(f[yi]));
    const o = pop.origin[k];
    custom.push([o.generation, o.index]);
    const feasible = pop.cv[k] <= 0;
    const rank = pop.rank[k];
    symbols.push(feasible ? "circle" : "x");
    colors.push(current && showPop.checked && rank > 0 ? "#b9c2d0" : color);
    text.push(`individual ${o.generation}/${o.index} · rank ${rank}${feasible ? "" : ` · infeasible (CV ${fmt(pop.cv[k], 3)})`}`);
  });
  return {
    type: "scatter", mode: "markers", name, x, y, customdata: custom, text,
    hovertemplate: `%{text}<br>${xAx.title}: %{x:.4g}<br>${yAx.title}: %{y:.4g}<extra>${name}</extra>`,
    marker: { size: current ? 9 : 7, color: colors, symbol: symbols, opacity: current ? 0.95 : 0.55,
      line: { width: current ? 0.5 : 0, color: "#fff" } },
  };
}

async function drawFront() {
  if (!state.job || state.shown === null) return;
  const gen = state.shown;
  const ticket = ++state.loading;
  let current;
  const overlays = [];
  try {
    current = await population(gen);
    for (const g of state.pinned) if (g !== gen) overlays.push([g, await population(g)]);
  } catch (err) {
    showMessage("job-error", "error", `Cannot load generation ${gen}: ${err.message}`);
    return;
  }
  if (ticket !== state.loading) return; // a newer slider position won
  showMessage("job-error", "error", "");
  const traces = overlays.map(([g, pop], k) => trace(pop, { name: `gen ${g}`, color: COLORS[(k + 1) % COLORS.length], current: false }));
  const label = showPop.checked ? `gen ${gen} population (grey: dominated)` : `gen ${gen} front`;
  traces.push(trace(current, { name: label, color: COLORS[0], current: true }));
  const [[, xAx], [, yAx]] = axes();
  const plot = document.getElementById("front-plot");
  await Plotly.react(plot, traces, layout({ xaxis: axis(xAx.title), yaxis: axis(yAx.title), uirevision: "front", showlegend: true }), PLOT_CONFIG);
  if (!plot.dataset.clickBound) {
    plot.on("plotly_click", (ev) => {
      const p = ev.points && ev.points[0];
      if (p && p.customdata) location.href = `/jobs/${jobId}/individuals/${p.customdata[0]}/${p.customdata[1]}`;
    });
    plot.dataset.clickBound = "1";
  }
  plot.dataset.generation = String(gen);
  plot.dataset.points = String(current.objectives.length);
  showMembers(state.job, gen).catch((err) => showMessage("job-error", "error", `Cannot load the members of generation ${gen}: ${err.message}`));
  showParcoords(state.job, gen, showPop.checked, current).catch((err) => {
    document.getElementById("parcoords-note").textContent = `· ${err.message}`;
  });
  const feasible = current.cv.filter((c) => c <= 0).length;
  const nFront = current.rank.filter((r) => r === 0).length;
  const note = document.getElementById("front-note");
  note.textContent =
    `· generation ${gen}: ${showPop.checked ? `${current.size} members, ` : ""}${nFront} on the first front, ${feasible} feasible` +
    (current.hypervolume == null ? "" : ` · HV ${fmt(current.hypervolume, 4)}`);
  // an empty first front is the normal early state of an unseeded job: say so, show the population
  const noFeasible = showPop.checked ? feasible === 0 : current.size === 0;
  plot.dataset.noFeasible = noFeasible ? "1" : "";
  showMessage("front-empty", "info", noFeasible
    ? `No feasible member yet in generation ${gen}: its first front is empty. The whole population is shown (× = infeasible, hover for its constraint violation).`
    : "");
  if (noFeasible && !showPop.checked) {
    showPop.checked = true;
    drawFront();
  }
}

function setShown(gen, { redraw = true } = {}) {
  state.shown = gen;
  slider.value = String(gen);
  genInput.value = String(gen);
  document.getElementById("gen-label").textContent = `generation ${gen} of ${state.job.generation}`;
  return redraw ? drawFront() : Promise.resolve();
}

function renderJob(job) {
  document.title = `catgait · job ${job.id}`;
  document.getElementById("job-title").textContent = `Job #${job.id}${job.name ? ` · ${job.name}` : ""}`;
  document.getElementById("job-status").replaceChildren(badge(job.status));
  const spec = job.spec;
  document.getElementById("job-sub").textContent =
    `${job.problem} · population ${spec.pop_size} · seed ${spec.seed}` + (spec.trial_seconds ? ` · ${spec.trial_seconds} s trials` : "");
  const stat = (k, v) => el("div", { class: "stat" }, el("div", { class: "k" }, k), el("div", { class: "v" }, v));
  const pending = job.pending_generation ? ` (gen ${job.pending_generation}: ${job.pending_done}/${job.pending_total})` : "";
  document.getElementById("job-stats").replaceChildren(
    stat("Generation", `${job.generation} / ${job.generations_total}`),
    stat("Evaluations", `${fmt(job.evaluations_done)}${pending}`),
    stat("Evaluations/s", job.evaluations_per_s == null ? "—" : fmt(job.evaluations_per_s, 3)),
    stat("ETA", fmtDuration(job.eta_s)),
    stat("Hypervolume", fmt(job.hypervolume, 4)),
  );
  document.getElementById("job-progress").replaceChildren(progressBar(job));
  for (const format of ["csv", "json", "npz"]) {
    const a = document.getElementById(`export-${format}`);
    a.href = `/api/jobs/${job.id}/export?format=${format}`;
    a.setAttribute("download", `catgait-job-${job.id}.${format}`);
  }
  document.getElementById("clone-link").href = `/?clone=${job.id}`;
  const allowed = allowedActions(job.status);
  for (const action of ["pause", "resume", "cancel"]) document.getElementById(`btn-${action}`).disabled = !allowed.has(action);
  if (job.error) showMessage("control-msg", "error", `Error: ${job.error.split("\n")[0]}`);
}

async function control(action) {
  if (action === "cancel" && !confirm(`Cancel job #${jobId}? A cancelled job cannot be resumed.`)) return;
  try {
    const job = await api(`/api/jobs/${jobId}/${action}`, { method: "POST" });
    showMessage("control-msg", "ok", `${action}: job is now ${job.status}`);
    await refresh();
  } catch (err) {
    showMessage("control-msg", "error", `${action} refused: ${err.message}`);
  }
}

function genAxis(gens) {
  // generations are integers: no 1.5 ticks on short runs
  return axis("Generation", gens.length <= 12 ? { dtick: 1 } : { tickformat: "d" });
}

function drawHistory() {
  const rows = decimate(state.history);
  const byWall = document.getElementById("conv-x").value === "wall";
  const t0 = state.job.started_at || (rows.length ? rows[0].committed_at - (rows[0].wall_s || 0) : 0);
  const gens = byWall ? rows.map((r) => r.committed_at - t0) : rows.map((r) => r.generation);
  const xAxis = byWall ? axis("Wall time since the job started (s)") : genAxis(gens);
  const conv = document.getElementById("convergence");
  const names = state.job.objective_names;
  if (conv.children.length !== names.length) {
    conv.replaceChildren(...names.map((n) => el("div", { class: "plot", id: `conv-${n}` })));
  }
  const levels = [["top10", "Top 10 %"], ["top20", "Top 20 %"], ["top50", "Top 50 %"]];
  for (const name of names) {
    const traces = levels.map(([key, label], k) => ({
      type: "scatter", mode: "lines", name: label, x: gens, line: { color: COLORS[k], width: 1.8 },
      y: rows.map((r) => (r.objectives && r.objectives[name] ? r.objectives[name][key] : null)),
    }));
    traces.push({ type: "scatter", mode: "lines", name: "best", x: gens, visible: "legendonly",
      line: { color: "#7a8597", width: 1, dash: "dot" },
      y: rows.map((r) => (r.objectives && r.objectives[name] ? r.objectives[name].best : null)) });
    Plotly.react(`conv-${name}`, traces, layout({
      title: { text: `${name} convergence`, font: { size: 13 }, x: 0.02 },
      xaxis: xAxis, yaxis: axis(objectiveTitle(state.job.problem, name)), uirevision: `${name}:${byWall}`,
    }), PLOT_CONFIG);
  }
  // scaled to the values (progress late in a run is a small change of a large number); "from 0" on demand
  const hv = rows.map((r) => r.hypervolume).filter((v) => v !== null && v !== undefined);
  const lo = hv.length ? Math.min(...hv) : 0, hi = hv.length ? Math.max(...hv) : 1;
  const pad = (hi - lo) * 0.08 || Math.max(hi * 0.05, 1e-3);
  const hvRange = document.getElementById("hv-zero").checked ? [0, hi + pad] : [Math.max(0, lo - pad), hi + pad];
  Plotly.react("hv-plot", [{
    type: "scatter", mode: gens.length > 60 ? "lines" : "lines+markers", name: "hypervolume", x: gens,
    y: rows.map((r) => r.hypervolume), line: { color: COLORS[0], width: 2 }, marker: { size: 5 },
    hovertemplate: `${byWall ? "%{x:.0f} s" : "generation %{x}"}<br>HV %{y:.4f}<extra></extra>`,
  }], layout({ xaxis: xAxis, yaxis: axis("Normalised hypervolume (–)", { range: hvRange }), showlegend: false }), PLOT_CONFIG);
  document.getElementById("hv-plot").dataset.range = hvRange.map((v) => v.toFixed(6)).join(",");
  Plotly.react("feasible-plot", [{
    type: "bar", name: "feasible", x: gens, y: rows.map((r) => r.n_feasible), marker: { color: COLORS[2] },
    hovertemplate: `${byWall ? "%{x:.0f} s" : "generation %{x}"}<br>%{y} feasible<extra></extra>`,
  }], layout({ xaxis: xAxis, yaxis: axis("Feasible members", { rangemode: "tozero", tickformat: "d" }), showlegend: false, margin: { l: 64, r: 16, t: 10, b: 44 } }), PLOT_CONFIG);
  document.getElementById("feasible-plot").dataset.points = String(rows.length);
  const ref = state.historyMeta && state.historyMeta.hypervolume_reference;
  document.getElementById("hv-rule").textContent = ref
    ? `Feasible members, objectives normalised to ideal (${ref.ideal.map((v) => fmt(v, 3)).join(", ")}) → reference (${ref.reference.map((v) => fmt(v, 3)).join(", ")}). ${ref.rule}.`
    : "";
  document.getElementById("hv-plot").dataset.points = String(state.history.length);
  const anyFeasible = state.history.some((r) => r.n_feasible > 0);
  showMessage("conv-empty", "info", state.history.length && !anyFeasible
    ? "No feasible member in any committed generation yet: the curves start with the first feasible one." : "");
}

// Per-generation summaries only: on the first load at most HISTORY_POINTS of them, evenly spread
// (a 2000-generation job need not be scored in full to draw its curves), then only the new ones on
// each poll (`since`).
const HISTORY_POINTS = 1000;
async function loadHistory() {
  const last = state.history.length ? state.history[state.history.length - 1].generation : 0;
  const data = await api(`/api/jobs/${jobId}/history?since=${last + 1}` + (last ? "" : `&max_points=${HISTORY_POINTS}`));
  state.historyMeta = data;
  state.history = state.history.concat(data.generations.filter((r) => r.generation > last));
  drawHistory();
}

// At most ~2000 points per curve: every k-th generation plus the latest (Plotly stays fast).
function decimate(rows, max = 2000) {
  if (rows.length <= max) return rows;
  const k = Math.ceil(rows.length / max);
  const out = rows.filter((_, i) => i % k === 0);
  if (out[out.length - 1] !== rows[rows.length - 1]) out.push(rows[rows.length - 1]);
  return out;
}

async function refresh() {
  const job = await api(`/api/jobs/${jobId}`);
  await loadCatalogue(job.problem);
  const grew = !state.job || job.generation !== state.job.generation;
  state.job = job;
  renderJob(job);
  if (job.generation < 1) {
    document.getElementById("gen-label").textContent = "no generation committed yet";
    const ended = isTerminal(job.status);
    document.getElementById("front-note").textContent = ended
      ? `· no generation was committed (${job.status})` : `· waiting for generation 1 (${job.status})`;
    return;
  }
  slider.max = String(job.generation);
  genInput.max = String(job.generation);
  slider.disabled = job.generation <= 1;
  genInput.disabled = job.generation <= 1;
  if (grew) {
    const first = state.shown === null;
    const drawn = first || follow.checked ? setShown(job.generation) : setShown(state.shown, { redraw: false });
    // first load: the front before the convergence curves (on a long job they are the slower part to draw)
    if (first) await drawn;
  }
  const lastSummary = state.history.length ? state.history[state.history.length - 1].generation : 0;
  if (lastSummary < job.generation) await loadHistory(); // also retries after a failed poll
  if (grew) await showFig16(job);
  if (grew || !isTerminal(job.status) || !state.evaluationsShown) {
    state.evaluationsShown = true;
    await showEvaluations(job);
  }
}

function pin(gens) {
  for (const g of gens) if (!state.pinned.includes(g)) state.pinned.push(g);
  state.pinned.sort((a, b) => a - b);
  while (state.pinned.length > 7) state.pinned.shift();
  drawFront();
}

let sliderTimer = null;
slider.addEventListener("input", () => {
  const g = Number(slider.value);
  follow.checked = g === state.job.generation;
  genInput.value = String(g);
  document.getElementById("gen-label").textContent = `generation ${g} of ${state.job.generation}`;
  clearTimeout(sliderTimer);
  sliderTimer = setTimeout(() => setShown(g), 120);
});
genInput.addEventListener("change", () => {
  const g = Math.round(Number(genInput.value));
  if (!state.job || !Number.isFinite(g)) return;
  const clamped = Math.min(Math.max(1, g), state.job.generation);
  follow.checked = clamped === state.job.generation;
  setShown(clamped);
});
follow.addEventListener("change", () => { if (follow.checked && state.job) setShown(state.job.generation); });
showPop.addEventListener("change", drawFront);
document.getElementById("btn-pin").addEventListener("click", () => state.shown && pin([state.shown]));
document.getElementById("btn-spread").addEventListener("click", () => {
  const n = state.job ? state.job.generation : 0;
  if (n < 2) return;
  state.pinned = [];
  pin([...new Set([0, 1, 2, 3, 4].map((k) => 1 + Math.round((k * (n - 1)) / 4)))]);
});
document.getElementById("btn-clear").addEventListener("click", () => { state.pinned = []; drawFront(); });
for (const action of ["pause", "resume", "cancel"]) {
  document.getElementById(`btn-${action}`).addEventListener("click", () => control(action));
}

document.getElementById("hv-zero").addEventListener("change", () => state.job && drawHistory());
document.getElementById("conv-x").addEventListener("change", () => state.job && drawHistory());
document.getElementById("parcoords-color").addEventListener("change", () => state.job && state.shown && showParcoords(state.job, state.shown, showPop.checked, state.fronts.get(`${showPop.checked ? "pop" : "front"}:${state.shown}`)));
document.getElementById("parcoords-genes").addEventListener("change", () => state.job && state.shown && showParcoords(state.job, state.shown, showPop.checked, state.fronts.get(`${showPop.checked ? "pop" : "front"}:${state.shown}`)));
setupTables(() => state.job);
setupHeader();
refresh()
  .then(() => {
    document.body.setAttribute("data-ready", "1");
  })
  .catch((err) => showMessage("job-error", "error", `Cannot load job ${jobId}: ${err.message}`));
poll(refresh, 2000);
