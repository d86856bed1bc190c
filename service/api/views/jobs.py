"""A job and its progress as the API returns it."""

from __future__ import annotations

from sqlalchemy.orm import Session

from service.api.hypervolume import generation_hv
from service.api.schemas import (
    JobOut,
)
from service.storage import reads


def job_out(session: Session, job_id: int, cache_ns: str) -> JobOut:
    p = reads.job_progress(session, job_id=job_id)
    job = p.job
    d = job.description
    hv = generation_hv(session, job, p.generations_done, cache_ns) if p.generations_done > 0 else None
    return JobOut(
        id=job.id,
        name=job.name,
        problem=job.problem,
        status=job.status,  # type: ignore[arg-type]
        spec=dict(job.spec),
        problem_settings=dict(d.config),
        objective_names=list(d.objective_names),
        constraint_names=list(d.constraint_names),
        n_var=d.n_var,
        generation=p.generations_done,
        generations_total=p.generations_total,
        evaluations_done=p.evaluations_done,
        evaluations_per_s=p.evals_per_s,
        eta_s=p.eta_s,
        hypervolume=hv,
        pending_generation=p.pending_generation,
        pending_done=p.pending_done,
        pending_total=p.pending_total,
        created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
        updated_at=job.updated_at,
        lease_owner=job.lease_owner,
        error=job.error,
    )
