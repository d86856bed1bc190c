"""One individual, and the evaluations card: counts by status, problem evaluations and
per-worker throughput (final generations' aggregates cached)."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.api import hypervolume as hvmod
from service.api.schemas import (
    EvaluationsOut,
    FailedEvaluationOut,
    IndividualOut,
    WorkerOut,
)
from service.api.views.common import retention_note
from service.storage import reads
from service.storage.reads import JobView


def individual_out(session: Session, job_id: int, gen: int, index: int) -> IndividualOut:
    job = reads.get_job(session, job_id=job_id)
    ind = reads.get_individual(session, job_id=job_id, gen=gen, index=index)
    d = job.description
    onames, cnames = list(d.objective_names), list(d.constraint_names)
    f = None if ind.f is None else np.asarray(ind.f).reshape(-1)
    g = None if ind.g is None else np.asarray(ind.g).reshape(-1)
    done = ind.status != "pending" and f is not None
    metrics: dict[str, Any] = dict(ind.metrics or {})
    return IndividualOut(
        job_id=job_id,
        generation=gen,
        index=index,
        status=ind.status,  # type: ignore[arg-type]
        genome=None if ind.x is None else [float(v) for v in np.asarray(ind.x).reshape(-1)],
        genome_note=None if ind.x is not None else retention_note(job, gen),
        objectives=dict(zip(onames, map(float, f), strict=False)) if done else None,
        constraints=dict(zip(cnames, map(float, g), strict=False)) if done and g is not None else None,
        feasible=None if not done else (ind.status == "done" and bool(np.all(g <= 0.0))),
        metrics=metrics,
        error=ind.error,
        attempts=ind.attempts,
        dispatches=ind.dispatches,
        duration_s=ind.duration_s,
        worker=ind.worker,
    )


# Evaluations of generations before the oldest one with a pending evaluation are final (committed:
# status, dispatches, worker and duration never change again), so their aggregates are kept per job
# and only newer rows are read per request: the dashboard's evaluations card on a 2000-generation
# job (2 million rows) then reads the last generation or two, not the whole table.
EVALUATION_SUMMARIES = hvmod.LRUCache(maxsize=256)


def _merge_workers(into: dict[Any, list[Any]], rows: list[reads.WorkerThroughput]) -> None:
    for w in rows:
        n, nf, busy, first, last = w.evaluations, w.failed, w.busy_s, w.first_at, w.last_at
        acc = into.setdefault(w.worker, [0, 0, 0.0, None, None])
        acc[0] += n
        acc[1] += nf
        acc[2] += busy
        acc[3] = first if acc[3] is None else (acc[3] if first is None else min(acc[3], first))
        acc[4] = last if acc[4] is None else (acc[4] if last is None else max(acc[4], last))


def _evaluation_summary(session: Session, job: JobView, cache_ns: str) -> dict[str, Any]:
    """The cached aggregates of the job's final evaluations, brought up to date: `upto` (generations
    <= upto are final), `counts`, `problems` (newest 200), `workers` (worker -> [n, failed, busy_s,
    first_at, last_at])."""
    key = ("evaluations", cache_ns, job.id, job.created_at)
    summary: dict[str, Any] = EVALUATION_SUMMARIES.get_or_compute(
        key, lambda: {"upto": 0, "counts": {}, "problems": [], "workers": {}, "lock": threading.Lock()})
    with summary["lock"]:
        lo, hi = summary["upto"], int(job.generations_done)
        if hi > lo:
            pending = reads.oldest_pending_gen(session, job_id=job.id, gen_lo=lo, gen_hi=hi)
            hi = hi if pending is None else pending - 1
        if hi > lo:
            for k, v in reads.evaluation_counts(session, job_id=job.id, gen_lo=lo, gen_hi=hi).items():
                summary["counts"][k] = summary["counts"].get(k, 0) + v
            new = [_problem_out(r) for r in reads.failed_evaluations(session, job_id=job.id, gen_lo=lo, gen_hi=hi)]
            summary["problems"] = (new + summary["problems"])[:200]
            rows = reads.worker_throughput(session, job_id=job.id, gen_lo=lo, gen_hi=hi)
            _merge_workers(summary["workers"], rows)
            summary["upto"] = hi
        return {"upto": summary["upto"], "counts": dict(summary["counts"]), "problems": list(summary["problems"]),
                "workers": {w: list(v) for w, v in summary["workers"].items()}}


def _problem_out(r: reads.ProblemEvaluation) -> FailedEvaluationOut:
    return FailedEvaluationOut(generation=r.gen, index=r.idx, status=r.status, attempts=r.attempts,
                               dispatches=r.dispatches, error=(r.error or "").splitlines()[0] if r.error else None,
                               worker=r.worker)


def evaluations_out(session: Session, job_id: int, cache_ns: str = "") -> EvaluationsOut:
    """Counts by status, problem evaluations (newest 200) and per-worker throughput over the whole
    job: the cached final part plus the rows of generations not final yet, read now."""
    job = reads.get_job(session, job_id=job_id)
    base = _evaluation_summary(session, job, cache_ns)
    upto = base["upto"]
    counts = base["counts"]
    for k, v in reads.evaluation_counts(session, job_id=job_id, gen_lo=upto).items():
        counts[k] = counts.get(k, 0) + v
    live = [_problem_out(r) for r in reads.failed_evaluations(session, job_id=job_id, gen_lo=upto)]
    problems = (live + base["problems"])[:200]
    merged = base["workers"]
    _merge_workers(merged, reads.worker_throughput(session, job_id=job_id, gen_lo=upto))
    workers = []
    for name in sorted(merged, key=lambda w: (w is None, w or "")):
        n, nf, busy, first, last = merged[name]
        span = (last - first) if isinstance(first, float) and isinstance(last, float) else 0.0
        workers.append(WorkerOut(worker=name, evaluations=int(n), failed=int(nf), busy_s=float(busy),
                                 evaluations_per_s=(n - 1) / span if span > 0 and n > 1 else None))
    return EvaluationsOut(job_id=job_id, counts={str(k): int(v) for k, v in counts.items()}, problems=problems,
                          workers=workers)
