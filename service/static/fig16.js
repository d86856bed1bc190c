// Thesis Fig. 16 of a cpg-gru job on its job page: commanded vs achieved speed over the trial and the
// realised gait (stance per leg over one stride), for the seeded initialised genome and the best
// optimised member side by side, as `catgait report` draws them. One read of GET /api/jobs/{id}/fig16
// (the stored rollouts; nothing is re-simulated), redone only when a new generation is committed.
import { LEG_COLORS, PLOT_CONFIG, api, axis, el, fmt, layout, showMessage } from "./common.js";

const Plotly = window.Plotly;
let shownGeneration = null;

// Per leg, its stance over one stride as [start, end) in cycles after FL's touchdown, split where it
// wraps past the stride's end (the same intervals as service/cli/cpg_report.stance_bars).
export function stanceBars(gait) {
  const bars = {};
  for (const leg of gait.legs) {
    const duty = gait.duty[leg], phase = gait.phase[leg];
    if (duty === null || phase === null || duty === undefined || phase === undefined) { bars[leg] = []; continue; }
    const start = ((phase % 1) + 1) % 1, end = start + Math.min(Math.max(duty, 0), 1);
    bars[leg] = [[start, Math.min(end, 1)]].concat(end > 1 ? [[0, end - 1]] : []);
  }
  return bars;
}

function speedPlot(div, run, range) {
  const t = run.target.map((_, i) => i * run.dt);
  const traces = [
    { type: "scatter", mode: "lines", name: "target v(t)", x: t, y: run.target, line: { color: "#222", width: 1.4, dash: "dash" } },
    { type: "scatter", mode: "lines", name: "achieved (0.25 s average)", x: t, y: run.achieved, line: { color: "#2f6fdf", width: 1.8 } },
  ];
  const shapes = run.fall_time === null ? [] : [{ type: "line", xref: "x", yref: "paper", x0: run.fall_time, x1: run.fall_time,
    y0: 0, y1: 1, line: { color: "#c53030", width: 1.5 } }];
  const notes = run.fall_time === null ? [] : [{ x: run.fall_time, y: 1, xref: "x", yref: "paper", yanchor: "bottom", showarrow: false,
    text: `fall at ${fmt(run.fall_speed, 3)} m/s`, font: { size: 10, color: "#c53030" } }];
  Plotly.react(div, traces, layout({
    xaxis: axis("time (s)"), yaxis: axis("body speed (m/s)", { range }), shapes, annotations: notes,
    legend: { orientation: "h", y: -0.25 },
  }), PLOT_CONFIG);
}

function gaitPlot(div, run) {
  const legs = run.gait.legs, bars = stanceBars(run.gait);
  const row = (leg) => legs.length - 1 - legs.indexOf(leg); // FL on top, as in the report
  const traces = legs.map((leg) => ({
    type: "bar", orientation: "h", name: leg, y: bars[leg].map(() => row(leg)), base: bars[leg].map((b) => b[0]),
    x: bars[leg].map((b) => b[1] - b[0]), marker: { color: LEG_COLORS[leg] }, width: 0.6,
    hovertemplate: `${leg} stance %{base:.2f}–%{customdata:.2f} of the stride<extra></extra>`, customdata: bars[leg].map((b) => b[1]),
  }));
  Plotly.react(div, traces, layout({
    barmode: "overlay", showlegend: false, margin: { l: 44, r: 16, t: 12, b: 46 },
    xaxis: axis("stride (cycles after FL touchdown)", { range: [0, 1] }),
    yaxis: axis("", { tickvals: legs.map(row), ticktext: legs, range: [-0.5, legs.length - 0.5], zeroline: false }),
  }), PLOT_CONFIG);
}

function panel(jobId, run, k, range) {
  // the digits of `catgait report`'s summary lines
  const fall = run.fall_time === null ? "no fall" : `fell at ${run.fall_time.toFixed(2)} s (v = ${run.fall_speed.toFixed(3)} m/s)`;
  const f = run.gait.stride_frequency;
  const speed = el("div", { class: "plot", id: `fig16-speed-${k}` });
  const gait = el("div", { class: "plot short", id: `fig16-gait-${k}` });
  const box = el("div", { class: "fig16-run", "data-label": run.label, "data-generation": String(run.generation), "data-index": String(run.index) },
    el("h3", { class: "small" }, el("a", { href: `/jobs/${jobId}/individuals/${run.generation}/${run.index}` },
      `${run.label} (generation ${run.generation}, member ${run.index})`)),
    el("div", { class: "muted small fig16-summary" },
      `${run.feasible ? "feasible" : "infeasible"} · ${fall} · RMS speed error ${run.speed_error.toFixed(3)} m/s · Γ_T ${run.torque.toFixed(1)}`),
    speed,
    el("div", { class: "muted small" }, `Realised gait after the 1 s warm-up: stance per leg over one stride` +
      (f ? ` (stride ${fmt(1 / f, 3)} s)` : " (no stride detected)")),
    gait);
  return { box, draw: () => { speedPlot(speed, run, range); gaitPlot(gait, run); } };
}

// Draw (or redraw after a new generation) the Fig. 16 card of a cpg-gru job; other problems hide it.
export async function showFig16(job) {
  const card = document.getElementById("fig16-card");
  if (job.problem !== "cpg-gru" || job.generation < 1) return;
  if (shownGeneration === job.generation) return;
  card.classList.remove("hidden");
  let fig;
  try {
    fig = await api(`/api/jobs/${job.id}/fig16`);
  } catch (err) {
    shownGeneration = job.generation; // a 409 (not seeded) does not change with new generations
    document.getElementById("fig16-panels").replaceChildren();
    showMessage("fig16-msg", "info", `No Fig. 16: ${err.message}`);
    return;
  }
  shownGeneration = job.generation;
  document.getElementById("fig16-msg").classList.add("hidden");
  document.getElementById("fig16-note").textContent = `· best chosen in generation ${fig.generation}`;
  const values = fig.runs.flatMap((r) => r.target.concat(r.achieved));
  const range = [Math.min(0, ...values) - 0.05, Math.max(...values) + 0.05]; // one speed scale for both
  const panels = fig.runs.map((run, k) => panel(job.id, run, k, range));
  document.getElementById("fig16-panels").replaceChildren(...panels.map((p) => p.box));
  panels.forEach((p) => p.draw());
  card.dataset.generation = String(fig.generation);
}
