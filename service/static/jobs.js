// Jobs page: every job with status, progress, rate and ETA (polled), and the submit form.
import { api, badge, el, fmt, fmtDuration, fmtTime, poll, progressBar, setupHeader, showMessage } from "./common.js";

const PAGE = 25;
const FALLBACK_PROBLEMS = [
  { name: "fixed-speed", rollout: true },
  { name: "cpg-gru", rollout: true },
  { name: "zdt1", rollout: false },
  { name: "zdt2", rollout: false },
  { name: "zdt3", rollout: false },
];
let offset = 0;
let problems = FALLBACK_PROBLEMS;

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

async function refresh() {
  let page;
  try {
    page = await api(`/api/jobs?limit=${PAGE}&offset=${offset}`);
    showMessage("jobs-error", "error", "");
  } catch (err) {
    showMessage("jobs-error", "error", `Cannot load jobs: ${err.message}`);
    return;
  }
  const body = document.getElementById("jobs-body");
  body.replaceChildren(...page.items.map(row));
  if (!page.items.length) {
    body.append(el("tr", {}, el("td", { colspan: 10, class: "muted" }, "No jobs yet — submit one below.")));
  }
  const running = page.items.filter((j) => j.status === "running").length;
  document.getElementById("jobs-summary").textContent = `${page.total} total · ${running} running on this page`;
  const last = Math.min(page.offset + page.items.length, page.total);
  document.getElementById("jobs-page-label").textContent = page.total ? `${page.offset + 1}–${last} of ${page.total}` : "";
  document.getElementById("jobs-newer").disabled = offset === 0;
  document.getElementById("jobs-older").disabled = last >= page.total;
}

function problemInfo(name) {
  return problems.find((p) => p.name === name) || { name, rollout: false };
}

function updateFormForProblem() {
  const info = problemInfo(document.getElementById("f-problem").value);
  document.getElementById("f-seconds-wrap").classList.toggle("hidden", !info.rollout);
  document.getElementById("f-seed-ref-wrap").classList.toggle("hidden", !info.rollout);
}

async function loadProblems() {
  try {
    const list = await api("/api/problems");
    const items = Array.isArray(list) ? list : list && list.items;
    if (Array.isArray(items) && items.length) problems = items;
  } catch {
    problems = FALLBACK_PROBLEMS; // older servers have no problem list; the API still validates
  }
  const select = document.getElementById("f-problem");
  select.replaceChildren(...problems.map((p) => el("option", { value: p.name }, p.name)));
  updateFormForProblem();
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
document.getElementById("f-problem").addEventListener("change", updateFormForProblem);
document.getElementById("submit-form").addEventListener("submit", submit);
document.getElementById("jobs-newer").addEventListener("click", () => { offset = Math.max(0, offset - PAGE); refresh(); });
document.getElementById("jobs-older").addEventListener("click", () => { offset += PAGE; refresh(); });
loadProblems();
refresh().then(() => document.body.setAttribute("data-ready", "1"));
poll(refresh, 2000);
