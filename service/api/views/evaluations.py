"""One individual, and the evaluations card: counts by status, problem evaluations and
per-worker throughput (final generations' totals as the commits stored them)."""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.api.schemas import (
    EvaluationsOut,
    FailedEvaluationOut,
    IndividualOut,
    WorkerOut,
)
from service.api.views.common import retention_note
from service.storage import reads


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


def _merge_workers(into: dict[Any, list[Any]], rows: list[reads.WorkerThroughput]) -> None:
    for w in rows:
        n, nf, busy, first, last = w.evaluations, w.failed, w.busy_s, w.first_at, w.last_at
        acc = into.setdefault(w.worker, [0, 0, 0.0, None, None])
        acc[0] += n
        acc[1] += nf
        acc[2] += busy
        acc[3] = first if acc[3] is None else (acc[3] if first is None else min(acc[3], first))
        acc[4] = last if acc[4] is None else (acc[4] if last is None else max(acc[4], last))


def _problem_out(r: reads.ProblemEvaluation) -> FailedEvaluationOut:
    return FailedEvaluationOut(generation=r.gen, index=r.idx, status=r.status, attempts=r.attempts,
                               dispatches=r.dispatches, error=(r.error or "").splitlines()[0] if r.error else None,
                               worker=r.worker)


def evaluations_out(session: Session, job_id: int) -> EvaluationsOut:
    """Counts by status, problem evaluations (newest 200) and per-worker throughput over the whole
    job. The final generations' part (1..`evaluations_final_gen`, none pending) is what the commits
    stored per worker; only the rows of newer generations are read, so the first request of a
    server process costs what every other one does (a 2000-generation job has 2 million rows)."""
    job = reads.get_job(session, job_id=job_id)
    upto = job.evaluations_final_gen
    final = reads.final_worker_throughput(session, job_id=job_id)
    merged: dict[Any, list[Any]] = {}
    _merge_workers(merged, final)
    counts: dict[str, int] = {}
    n_failed = sum(w.failed for w in final)
    n_done = sum(w.evaluations for w in final) - n_failed
    for k, v in (("done", n_done), ("failed", n_failed)):
        if v:
            counts[k] = v
    for k, v in reads.evaluation_counts(session, job_id=job_id, gen_lo=upto).items():
        counts[k] = counts.get(k, 0) + v
    problems = [_problem_out(r) for r in reads.failed_evaluations(session, job_id=job_id)]
    _merge_workers(merged, reads.worker_throughput(session, job_id=job_id, gen_lo=upto))
    workers = []
    for name in sorted(merged, key=lambda w: (w is None, w or "")):
        n, nf, busy, first, last = merged[name]
        span = (last - first) if isinstance(first, float) and isinstance(last, float) else 0.0
        workers.append(WorkerOut(worker=name, evaluations=int(n), failed=int(nf), busy_s=float(busy),
                                 evaluations_per_s=(n - 1) / span if span > 0 and n > 1 else None))
    return EvaluationsOut(job_id=job_id, counts={str(k): int(v) for k, v in counts.items()}, problems=problems,
                          workers=workers)
