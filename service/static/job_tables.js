// Job page, lower half: the sortable, filterable table of a generation's members (-> compare page),
// genes in parallel coordinates, and the evaluations card (failed / re-dispatched, per-worker throughput).
import { PLOT_CONFIG, api, el, fmt, layout, objectiveAxis, problemInfo } from "./common.js";

const Plotly = window.Plotly;
const KEY_METRICS = ["mean_speed", "stride_frequency", "stride_length", "fell"];
const t = { job: null, gen: null, members: [], sortKey: "rank", sortDir: 1, selected: new Set() };

function columns(job, data) {
  const cols = [
    { key: "individual", label: "individual", value: (m) => `${m.generation}/${m.index}`, sort: (m) => m.generation * 1e6 + m.index },
    { key: "rank", label: "rank", value: (m) => m.rank, title: "0: first front; -1: infeasible (not ranked)" },
    { key: "cv", label: "CV", value: (m) => m.cv, title: "constraint violation (0: feasible)" },
  ];
  data.objective_names.forEach((name, j) => {
    const ax = objectiveAxis(job.problem, name);
    cols.push({ key: `obj:${name}`, label: ax.title, value: (m) => ax.map(m.objectives[j]) });
  });
  data.constraint_names.forEach((name, j) => {
    cols.push({ key: `con:${name}`, label: name, value: (m) => m.constraints[j], title: "feasible when <= 0" });
  });
  const units = problemInfo(job.problem).metric_units || {};
  for (const k of KEY_METRICS) {
    if (data.members.some((m) => k in (m.metrics || {}))) {
      cols.push({ key: `m:${k}`, label: `${k}${units[k] ? ` (${units[k]})` : ""}`, value: (m) => (m.metrics || {})[k] });
    }
  }
  cols.push({ key: "status", label: "status", value: (m) => m.status });
  cols.push({ key: "worker", label: "worker", value: (m) => m.worker || "" });
  cols.push({ key: "duration", label: "eval s", value: (m) => m.duration_s });
  return cols;
}

// "rank=0", "cv>0", "worker:1001", or plain text matched against the whole row.
function matches(m, cols, filter) {
  for (const token of filter.split(/\s+/).filter(Boolean)) {
    const op = token.match(/^([\w:.-]+?)(<=|>=|=|<|>|:)(.+)$/);
    if (op) {
      const [, key, rel, raw] = op;
      const col = cols.find((c) => c.key === key || c.key.endsWith(`:${key}`) || c.label === key);
      if (!col) return false;
      const v = col.value(m);
      const num = Number(raw);
      if (rel === ":") { if (!String(v).toLowerCase().includes(raw.toLowerCase())) return false; continue; }
      if (!Number.isFinite(num) || typeof v !== "number") { if (rel === "=" && String(v) === raw) continue; return false; }
      if ((rel === "=" && v !== num) || (rel === "<" && !(v < num)) || (rel === ">" && !(v > num)) ||
          (rel === "<=" && !(v <= num)) || (rel === ">=" && !(v >= num))) return false;
    } else {
      const text = cols.map((c) => String(c.value(m))).join(" ").toLowerCase();
      if (!text.includes(token.toLowerCase())) return false;
    }
  }
  return true;
}

function renderMembers() {
  const table = document.getElementById("members-table");
  const data = t.data;
  if (!data) return;
  const cols = columns(t.job, data);
  const filter = document.getElementById("members-filter").value.trim();
  const feasibleOnly = document.getElementById("members-feasible").checked;
  const col = cols.find((c) => c.key === t.sortKey) || cols[1];
  const sortVal = (m) => (col.sort ? col.sort(m) : col.value(m));
  const rows = data.members.filter((m) => (!feasibleOnly || m.cv <= 0) && matches(m, cols, filter));
  rows.sort((a, b) => {
    const x = sortVal(a), y = sortVal(b);
    if (x === y) return a.position - b.position;
    if (x === null || x === undefined) return 1;
    if (y === null || y === undefined) return -1;
    return (x < y ? -1 : 1) * t.sortDir;
  });
  const head = el("tr", {}, el("th", {}, ""), ...cols.map((c) => el("th", {
    "data-sort": c.key, class: c.key === t.sortKey ? (t.sortDir > 0 ? "asc" : "desc") : undefined, title: c.title,
    onclick: () => { t.sortDir = t.sortKey === c.key ? -t.sortDir : 1; t.sortKey = c.key; renderMembers(); },
  }, c.label)));
  const body = rows.map((m) => {
    const key = `${m.generation}/${m.index}`;
    const box = el("input", { type: "checkbox", checked: t.selected.has(key), "data-key": key,
      onchange: (ev) => { if (ev.target.checked) t.selected.add(key); else t.selected.delete(key); updateCompare(); } });
    return el("tr", { class: m.cv > 0 ? "infeasible" : undefined, "data-key": key },
      el("td", {}, box),
      ...cols.map((c) => {
        const v = c.value(m);
        const text = typeof v === "number" ? fmt(v, 4) : typeof v === "boolean" ? (v ? "yes" : "no") : (v ?? "—");
        return el("td", { class: typeof v === "number" ? "num" : undefined },
          c.key === "individual" ? el("a", { href: `/jobs/${t.job.id}/individuals/${key}` }, key) : text);
      }));
  });
  table.replaceChildren(el("thead", {}, head), el("tbody", {}, ...body));
  table.dataset.rows = String(rows.length);
  table.dataset.generation = String(data.generation);
  document.getElementById("members-note").textContent =
    `· generation ${data.generation}: ${rows.length} of ${data.members.length} shown · click a header to sort`;
}

function updateCompare() {
  const btn = document.getElementById("btn-compare");
  btn.disabled = t.selected.size < 2;
  btn.textContent = t.selected.size ? `Compare selected (${t.selected.size})` : "Compare selected";
}

export async function showMembers(job, gen) {
  t.job = job;
  if (t.gen === gen && t.data) return;
  t.gen = gen;
  // only the metrics the table shows (a cpg-gru member's metrics hold a 2 kB speed trace)
  t.data = await api(`/api/jobs/${job.id}/generations/${gen}/members?metrics=${KEY_METRICS.join(",")}`);
  renderMembers();
}

// Genes of the generation's population (or, where retention pruned it, of its first front). `shown`
// is the genome-less population or front the scatter drew (names, sizes, whether genomes are
// kept); only the (at most 60) plotted gene columns are then asked for.
export async function showParcoords(job, gen, wantPopulation, shown) {
  const light = (kind) => api(kind === "pop" ? `/api/jobs/${job.id}/generations/${gen}?genomes=false`
    : `/api/jobs/${job.id}/pareto?generation=${gen}&genomes=false`);
  let kind = wantPopulation ? "pop" : "front";
  let meta = shown && shown.generation === gen ? shown : await light(kind);
  if (kind === "pop" && !meta.genomes_retained) {
    kind = "front";
    meta = await light("front");
  }
  const note = document.getElementById("parcoords-note");
  const plot = document.getElementById("parcoords-plot");
  const select = document.getElementById("parcoords-color");
  if (select.options.length !== meta.objective_names.length) {
    select.replaceChildren(...meta.objective_names.map((n) => el("option", { value: n }, objectiveAxis(job.problem, n).title)));
  }
  if (!meta.genomes_retained || !meta.size) {
    note.textContent = `· generation ${gen}: ${meta.size ? meta.genome_note || "no genomes" : "no member on the first front yet"}`;
    Plotly.purge(plot);
    plot.dataset.dims = "0";
    return;
  }
  const names = meta.var_names.length ? meta.var_names : Array.from({ length: job.n_var }, (_, i) => `x${i}`);
  const wanted = document.getElementById("parcoords-genes").value.split(",").map((s) => s.trim()).filter(Boolean);
  let idx = names.map((_, i) => i);
  if (wanted.length) {
    // a name, an index, or else every gene whose name contains the text (e.g. "duty")
    const pick = (w) => (names.includes(w) ? [names.indexOf(w)] : /^\d+$/.test(w) ? [Number(w)]
      : names.flatMap((n, i) => (n.includes(w) ? [i] : [])));
    idx = wanted.flatMap(pick)
      .filter((i, k, a) => i < names.length && a.indexOf(i) === k);
  }
  idx = idx.slice(0, 60); // Plotly stays readable (and fast) up to a few dozen axes
  if (!idx.length) {
    note.textContent = `· generation ${gen}: no gene matches "${wanted.join(", ")}"`;
    Plotly.purge(plot);
    plot.dataset.dims = "0";
    return;
  }
  const base = kind === "pop" ? `/api/jobs/${job.id}/generations/${gen}?` : `/api/jobs/${job.id}/pareto?generation=${gen}&`;
  const pop = await api(`${base}genes=${idx.join(",")}`);
  if (!pop.genomes) {
    note.textContent = `· generation ${gen}: ${pop.genome_note || "no genomes"}`;
    Plotly.purge(plot);
    plot.dataset.dims = "0";
    return;
  }
  const colorName = select.value || pop.objective_names[0];
  const ax = objectiveAxis(job.problem, colorName);
  const ci = pop.objective_names.indexOf(colorName);
  const color = pop.objectives.map((f) => ax.map(f[ci]));
  await Plotly.react(plot, [{
    type: "parcoords",
    line: { color, colorscale: "Viridis", showscale: true, colorbar: { title: { text: ax.title, side: "right" } } },
    dimensions: idx.map((i, k) => ({ label: names[i], values: pop.genomes.map((x) => x[k]) })),
  }], layout({ margin: { l: 60, r: 80, t: 60, b: 30 } }), PLOT_CONFIG);
  plot.dataset.dims = String(idx.length);
  plot.dataset.lines = String(pop.genomes.length);
  note.textContent = `· generation ${gen}, ${kind === "pop" ? "population" : "first front"}: ` +
    `${pop.size} members × ${idx.length} genes, coloured by ${ax.title}`;
}

export async function showEvaluations(job) {
  const ev = await api(`/api/jobs/${job.id}/evaluations`);
  const counts = Object.entries(ev.counts).map(([k, v]) => `${v} ${k}`).join(", ") || "none yet";
  document.getElementById("evals-note").textContent = `· stored evaluations: ${counts}`;
  const probs = document.getElementById("evals-problems");
  probs.replaceChildren(
    el("thead", {}, el("tr", {}, ...["individual", "status", "attempts", "dispatches", "worker", "error"].map((h) => el("th", {}, h)))),
    el("tbody", {}, ...(ev.problems.length ? ev.problems.map((p) => el("tr", {},
      el("td", {}, el("a", { href: `/jobs/${job.id}/individuals/${p.generation}/${p.index}` }, `${p.generation}/${p.index}`)),
      el("td", {}, p.status), el("td", { class: "num" }, p.attempts), el("td", { class: "num" }, p.dispatches),
      el("td", {}, p.worker || "—"), el("td", { class: "muted", title: p.error || "" }, (p.error || "").slice(0, 90)))) :
      [el("tr", {}, el("td", { colspan: 6, class: "muted" }, "None: every evaluation succeeded on its first dispatch."))])),
  );
  probs.dataset.rows = String(ev.problems.length);
  const workers = document.getElementById("evals-workers");
  workers.replaceChildren(
    el("thead", {}, el("tr", {}, ...["worker", "evaluations", "failed", "busy s", "eval/s"].map((h) => el("th", {}, h)))),
    el("tbody", {}, ...ev.workers.map((w) => el("tr", {}, el("td", {}, w.worker || "—"), el("td", { class: "num" }, w.evaluations),
      el("td", { class: "num" }, w.failed), el("td", { class: "num" }, fmt(w.busy_s, 3)),
      el("td", { class: "num" }, w.evaluations_per_s == null ? "—" : fmt(w.evaluations_per_s, 3))))),
  );
  workers.dataset.rows = String(ev.workers.length);
}

export function setupTables(getJob) {
  document.getElementById("members-filter").addEventListener("input", renderMembers);
  document.getElementById("members-feasible").addEventListener("change", renderMembers);
  document.getElementById("btn-compare").addEventListener("click", () => {
    const job = getJob();
    if (job && t.selected.size >= 2) location.href = `/jobs/${job.id}/compare?ind=${[...t.selected].join(",")}`;
  });
}
