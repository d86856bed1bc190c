// Jobs page: every job with status, progress, rate and ETA (polled), search, and the submit form
// (problems and their options from /api/problems; ?clone=ID fills it with that job's spec).
import {
  api, badge, el, fmt, fmtDuration, fmtTime, loadCatalogue, poll, progressBar, setupHeader, showMessage,
} from "./common.js";

const PAGE = 25;
let offset = 0;
let problems = [];

function row(job) {
  const gen = `${job.generation} / ${job.generations_total}`;
  const tr = el(
    "tr",
    { class: "link", "data-job-id": job.id, onclick: () => (location.href = `/jobs/${job.id}`) },
    el("td", {}, el("a", { href: `/jobs/${job.id}` }, `#${job.id}`), job.name ? el("span", { class: "muted" }, ` ${job.name}`) : null),
    el("td", {}, job.problem),
    el("td", {}, badge(job.status), job.error ? el("div", { class: "small muted", title: job.error }, job.error.split("\n")[0].slice(0, 60)) : null),
    el("td", {}, progressBar(job)),
    el("td", { class: "num" }, gen),
    el("td", { class: "num" }, fmt(job.evaluations_done)),
    el("td", { class: "num" }, job.evaluations_per_s == null ? "—" : fmt(job.evaluations_per_s, 3)),
    el("td", { class: "num" }, fmtDuration(job.eta_s)),
    el("td", { class: "num" }, fmt(job.hypervolume, 4)),
    el("td", { class: "small muted" }, fmtTime(job.created_at)),
  );
  return tr;
}

function searchQuery() {
  const q = document.getElementById("jobs-search").value.trim();
  const status = document.getElementById("jobs-status").value;
  return `${q ? `&q=${encodeURIComponent(q)}` : ""}${status ? `&status=${encodeURIComponent(status)}` : ""}`;
}

async function refresh() {
  let page;
  try {
    page = await api(`/api/jobs?limit=${PAGE}&offset=${offset}${searchQuery()}`);
    showMessage("jobs-error", "error", "");
  } catch (err) {
    showMessage("jobs-error", "error", `Cannot load jobs: ${err.message}`);
    return;
  }
  const body = document.getElementById("jobs-body");
  body.replaceChildren(...page.items.map(row));
  if (!page.items.length) {
    const filtered = searchQuery() !== "";
    body.append(el("tr", {}, el("td", { colspan: 10, class: "muted" }, filtered ? "No job matches the search." : "No jobs yet — submit one below.")));
  }
  const running = page.items.filter((j) => j.status === "running").length;
  document.getElementById("jobs-summary").textContent = `${page.total} total · ${running} running on this page`;
  const last = Math.min(page.offset + page.items.length, page.total);
  document.getElementById("jobs-page-label").textContent = page.total ? `${page.offset + 1}–${last} of ${page.total}` : "";
  document.getElementById("jobs-newer").disabled = offset === 0;
  document.getElementById("jobs-older").disabled = last >= page.total;
}

function problemInfo(name) {
  return problems.find((p) => p.name === name) || { name, rollout: false, options: [] };
}

// How an option is typed in: a select for booleans, a number field, JSON for objects and arrays, plain
// text for strings; an option that is a string or a structure ("str | list[...]") takes either.
function optionKind(o) {
  const t = o.type;
  if (t === "boolean") return "boolean";
  const text = /\bstr(ing)?\b/.test(t);
  const structured = (typeof o.default === "object" && o.default !== null) || /object|array|list/.test(t);
  if (text) return structured ? "text-or-json" : "text";
  return structured ? "json" : "number";
}

// One input per problem_config option: empty = the default (shown as placeholder), JSON for objects.
function renderOptions() {
  const info = problemInfo(document.getElementById("f-problem").value);
  const box = document.getElementById("f-options");
  const fields = info.options.filter((o) => !o.job_field).map((o) => {
    const bounds = o.minimum !== null || o.maximum !== null ? ` · bounds [${o.minimum ?? ""}, ${o.maximum ?? ""}]` : "";
    const title = `${o.meaning}${o.unit ? ` (${o.unit})` : ""} · ${o.type}${bounds}`;
    const kind = optionKind(o);
    const input = kind === "boolean"
      ? el("select", { "data-option": o.name, "data-kind": "boolean" }, el("option", { value: "" }, `default (${o.default})`),
        el("option", { value: "true" }, "true"), el("option", { value: "false" }, "false"))
      : kind === "number"
        ? el("input", { type: "number", step: "any", "data-option": o.name, "data-kind": "number",
          placeholder: String(o.default ?? "none"), min: o.minimum ?? undefined, max: o.maximum ?? undefined })
        : el("input", { type: "text", "data-option": o.name, "data-kind": kind,
          placeholder: kind === "json" ? "default (JSON to override)" : `${o.default ?? "none"}${kind === "text-or-json" ? " (or JSON)" : ""}` });
    return el("label", { class: "field", title }, `${o.name}${o.unit ? ` (${o.unit})` : ""}`, input);
  });
  box.replaceChildren(...fields);
  document.getElementById("f-options-wrap").classList.toggle("hidden", !fields.length);
}

async function updateFormForProblem() {
  const name = document.getElementById("f-problem").value;
  const info = problemInfo(name);
  document.getElementById("f-seconds-wrap").classList.toggle("hidden", !info.rollout);
  document.getElementById("f-seed-ref-wrap").classList.toggle("hidden", !info.rollout);
  const box = document.getElementById("f-options");
  box.dataset.problem = "";
  const catalogue = await loadCatalogue(name); // the options of the chosen problem only
  problems = [...catalogue.problems.values()];
  if (document.getElementById("f-problem").value !== name) return; // changed again meanwhile
  renderOptions();
  box.dataset.problem = name;
}

async function loadProblems() {
  const catalogue = await loadCatalogue();
  problems = [...catalogue.problems.values()];
  const select = document.getElementById("f-problem");
  select.replaceChildren(...problems.map((p) => el("option", { value: p.name }, p.name)));
  const statuses = document.getElementById("jobs-status");
  statuses.replaceChildren(el("option", { value: "" }, "any status"), ...catalogue.machine.statuses.map((s) => el("option", { value: s }, s)));
  updateFormForProblem().catch((err) => showMessage("submit-msg", "error", `Cannot load the problem's options: ${err.message}`));
}

// ?clone=ID: the form holds that job's spec (a new seed is not chosen: the clone reproduces it).
async function cloneFrom(id) {
  const job = await api(`/api/jobs/${id}`);
  const form = document.getElementById("submit-form");
  const spec = job.spec;
  form.elements.problem.value = job.problem;
  await updateFormForProblem();
  form.elements.name.value = `copy of #${job.id}${job.name ? ` ${job.name}` : ""}`.slice(0, 200);
  for (const k of ["pop_size", "generations", "seed", "keep_every_k", "trial_seconds"]) {
    if (form.elements[k] && spec[k] !== null && spec[k] !== undefined) form.elements[k].value = String(spec[k]);
  }
  form.elements.seed_with_reference.checked = Boolean(spec.seed_with_reference);
  for (const [k, v] of Object.entries(spec.problem_config || {})) {
    const input = form.querySelector(`[data-option="${k}"]`);
    if (input) input.value = typeof v === "object" ? JSON.stringify(v) : String(v);
  }
  showMessage("submit-msg", "info", `The form holds job #${job.id}'s spec (same seed: the clone reproduces it). Change what you like and submit.`);
  document.getElementById("submit-form").scrollIntoView();
}

// The same request a CLI or script would send: POST /api/jobs with the job spec, token in the header.
function specFromForm(form) {
  const data = new FormData(form);
  const problem = data.get("problem");
  const spec = { problem };
  const ints = ["pop_size", "generations", "seed", "keep_every_k"];
  for (const k of ints) {
    const v = String(data.get(k) ?? "").trim();
    if (v !== "") spec[k] = Number(v);
  }
  const name = String(data.get("name") || "").trim();
  if (name) spec.name = name;
  if (problemInfo(problem).rollout) {
    const secs = String(data.get("trial_seconds") ?? "").trim();
    if (secs !== "") spec.trial_seconds = Number(secs);
    if (data.get("seed_with_reference")) spec.seed_with_reference = true;
  }
  const config = {};
  for (const input of form.querySelectorAll("[data-option]")) {
    const v = String(input.value).trim();
    if (v === "") continue;
    const kind = input.dataset.kind;
    if (kind === "boolean") config[input.dataset.option] = v === "true";
    else if (kind === "number") config[input.dataset.option] = Number(v);
    else if (kind === "text" || (kind === "text-or-json" && !/^[[{]/.test(v))) config[input.dataset.option] = v;
    else {
      try {
        config[input.dataset.option] = JSON.parse(v);
      } catch {
        throw new Error(`${input.dataset.option}: not valid JSON`);
      }
    }
  }
  if (Object.keys(config).length) spec.problem_config = config;
  return spec;
}

async function submit(event) {
  event.preventDefault();
  const form = event.target;
  const button = document.getElementById("submit-button");
  button.disabled = true;
  try {
    const job = await api("/api/jobs", { method: "POST", body: specFromForm(form) });
    const msg = document.getElementById("submit-msg");
    msg.className = "msg ok";
    msg.replaceChildren("Created ", el("a", { href: `/jobs/${job.id}`, id: "created-job-link" }, `job #${job.id}`),
      ` (${job.problem}, seed ${job.spec.seed}) — queued.`);
    offset = 0;
    await refresh();
  } catch (err) {
    showMessage("submit-msg", "error", `Not submitted: ${err.message}`);
  } finally {
    button.disabled = false;
  }
}

setupHeader();
document.getElementById("f-problem").addEventListener("change", () => updateFormForProblem().catch((err) =>
  showMessage("submit-msg", "error", `Cannot load the problem's options: ${err.message}`)));
document.getElementById("submit-form").addEventListener("submit", submit);
document.getElementById("jobs-newer").addEventListener("click", () => { offset = Math.max(0, offset - PAGE); refresh(); });
document.getElementById("jobs-older").addEventListener("click", () => { offset += PAGE; refresh(); });
let searchTimer = null;
document.getElementById("jobs-search").addEventListener("input", () => {
  clearTimeout(searchTimer);
  searchTimer = setTimeout(() => { offset = 0; refresh(); }, 200);
});
document.getElementById("jobs-status").addEventListener("change", () => { offset = 0; refresh(); });
const cloneId = new URLSearchParams(location.search).get("clone");
loadProblems()
  .then(() => (cloneId ? cloneFrom(Number(cloneId)) : null))
  .catch((err) => showMessage("submit-msg", "error", `Cannot load the problem list: ${err.message}`))
  .then(() => refresh())
  .then(() => document.body.setAttribute("data-ready", "1"));
poll(refresh, 2000);
