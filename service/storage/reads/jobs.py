"""Reads of the jobs table: one job, pages of jobs (optionally searched), counts for /metrics, and
the progress of a job (its counters plus the labelled progress of the pending generation)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.jobs.description import ProblemDescription
from service.jobs.spec import JobSpec
from service.storage.errors import JobNotFound
from service.storage.models import EvaluationRow, GenerationRow, JobRow, db_now


@dataclass(frozen=True)
class JobView:
    """A job as read: the stored spec and problem description (as written at submission), status,
    lease and counters. A snapshot, detached from the session that read it."""

    id: int
    name: str | None
    problem: str
    spec: dict[str, Any]
    problem_description: dict[str, Any]
    status: str
    lease_owner: str | None
    lease_expires_at: float | None
    heartbeat_at: float | None
    created_at: float
    started_at: float | None
    finished_at: float | None
    updated_at: float | None
    generations_done: int
    evaluations_done: int
    claims: int
    error: str | None
    evaluations_final_gen: int = 0  # generations 1..this have only final evaluations (`evaluation_workers`)

    @classmethod
    def from_row(cls, row: JobRow) -> JobView:
        """The one place a job row becomes a JobView."""
        return cls(
            id=row.id, name=row.name, problem=row.problem, spec=dict(row.spec),
            problem_description=dict(row.problem_description or {}), status=row.status,
            lease_owner=row.lease_owner, lease_expires_at=row.lease_expires_at, heartbeat_at=row.heartbeat_at,
            created_at=row.created_at, started_at=row.started_at, finished_at=row.finished_at,
            updated_at=row.updated_at, generations_done=int(row.generations_done or 0),
            evaluations_done=int(row.evaluations_done or 0), claims=int(row.claims or 0), error=row.error,
            evaluations_final_gen=int(row.evaluations_final_gen or 0),
        )

    @property
    def job_spec(self) -> JobSpec:
        """The stored spec, validated (parsed when asked: a page of jobs need not parse every spec)."""
        return JobSpec.model_validate(self.spec)

    @property
    def description(self) -> ProblemDescription:
        """`problem_description`, typed (what the problem was built as at submission)."""
        return ProblemDescription.from_stored(self.problem_description)


@dataclass(frozen=True)
class JobProgress:
    job: JobView
    generations_total: int
    generations_done: int
    evaluations_done: int  # counted by NSGA-II up to the last committed generation
    pending_generation: int | None  # generation being evaluated (offspring stored, not committed)
    pending_done: int  # results already stored for it
    pending_total: int
    evals_per_s: float | None  # over the last (up to) 10 committed generations
    eta_s: float | None
    lease_remaining_s: float | None  # by the database clock


def get_job(session: Session, *, job_id: int) -> JobView:
    """The job as it is now in the database (never a stale copy from the session's identity map)."""
    row = session.get(JobRow, job_id, populate_existing=True)
    if row is None:
        raise JobNotFound(f"job {job_id} not found")
    return JobView.from_row(row)


def _job_filter(q: str | None, status: str | None) -> list[Any]:
    cond: list[Any] = []
    if status is not None:
        cond.append(JobRow.status == status)
    if q:  # case-insensitive substring; autoescape: `%` and `_` in q are matched as themselves
        cond.append(func.coalesce(JobRow.name, "").icontains(q, autoescape=True)
                    | JobRow.problem.icontains(q, autoescape=True))
    return cond


def list_jobs(
    session: Session, *, status: str | None = None, q: str | None = None, limit: int = 100, offset: int = 0
) -> list[JobView]:
    """Newest first; `status` filters, `q` keeps jobs whose name or problem contains it (any case)."""
    query = select(JobRow).where(*_job_filter(q, status)).order_by(JobRow.id.desc()).limit(limit).offset(offset)
    return [JobView.from_row(r) for r in session.scalars(query.execution_options(populate_existing=True))]


def count_jobs(session: Session, *, status: str | None = None, q: str | None = None) -> int:
    """How many jobs `list_jobs` pages through for the same filters."""
    return int(session.execute(select(func.count()).select_from(JobRow).where(*_job_filter(q, status))).scalar_one())


def jobs_by_status(session: Session) -> dict[str, int]:
    rows = session.execute(select(JobRow.status, func.count()).group_by(JobRow.status)).all()
    return {str(status): int(n) for status, n in rows}


def job_problems(session: Session) -> list[str]:
    """The problem names the stored jobs use, sorted (what a dashboard of this database describes)."""
    return sorted(session.scalars(select(JobRow.problem).distinct()))


def job_totals(session: Session) -> dict[str, int]:
    """Committed generations and NSGA-II-counted evaluations summed over all jobs."""
    row = session.execute(
        select(func.coalesce(func.sum(JobRow.generations_done), 0), func.coalesce(func.sum(JobRow.evaluations_done), 0))
    ).one()
    return {"generations": int(row[0]), "evaluations": int(row[1])}


def job_progress(session: Session, *, job_id: int) -> JobProgress:
    job = get_job(session, job_id=job_id)
    total = job.job_spec.generations
    pend = session.execute(
        select(GenerationRow.gen, GenerationRow.n_offspring)
        .where(GenerationRow.job_id == job_id, GenerationRow.state == "pending")
        .order_by(GenerationRow.gen.desc())
        .limit(1)
    ).one_or_none()
    pending_done = 0
    if pend is not None:
        pending_done = session.execute(
            select(func.count()).where(
                EvaluationRow.job_id == job_id, EvaluationRow.gen == pend.gen, EvaluationRow.status != "pending"
            )
        ).scalar_one()
    recent = session.execute(
        select(GenerationRow.wall_s, GenerationRow.n_offspring)
        .where(GenerationRow.job_id == job_id, GenerationRow.state == "committed", GenerationRow.wall_s.is_not(None))
        .order_by(GenerationRow.gen.desc())
        .limit(10)
    ).all()
    wall = sum(r.wall_s for r in recent)
    rate = sum(r.n_offspring for r in recent) / wall if recent and wall > 0 else None
    gen_s = wall / len(recent) if recent else None
    eta = gen_s * (total - job.generations_done) if gen_s is not None and job.status in ("running", "queued") else None
    lease = job.lease_expires_at - db_now(session) if job.lease_expires_at is not None else None
    return JobProgress(
        job=job,
        generations_total=total,
        generations_done=job.generations_done,
        evaluations_done=job.evaluations_done,
        pending_generation=pend.gen if pend else None,
        pending_done=int(pending_done),
        pending_total=int(pend.n_offspring) if pend else 0,
        evals_per_s=rate,
        eta_s=eta,
        lease_remaining_s=lease,
    )
