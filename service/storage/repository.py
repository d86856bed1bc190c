"""Repository functions: the writes of jobs and leases, and the one transaction helper. Reads are in
`storage.reads`, the writes of generations and results in `storage.generations`.

Write functions commit their own transaction before returning (a returned write is durable), take
keyword-only arguments, and follow the storage contract in docs/storage.md:
  * a job's spec is immutable; only the lease holder advances a running job (writes are fenced by
    `lease_owner` and a lease expiry compared with the *database* clock);
  * a committed generation is immutable (except for retention pruning of genome blobs);
  * an evaluation result is written once: a retry that brings the same result is a no-op, one that
    brings a different result is refused (reported as a conflict) and the first result stays.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from sqlalchemy import case, delete, func, or_, select, update
from sqlalchemy.orm import Session

from service.jobs.spec import ValidJob
from service.storage.errors import IllegalTransition as IllegalTransition
from service.storage.errors import JobNotFound as JobNotFound
from service.storage.errors import LeaseLost as LeaseLost
from service.storage.errors import StorageError as StorageError
from service.storage.models import (
    ArchiveRow,
    EvaluationRow,
    EvaluationWorkerRow,
    FrontGenomeRow,
    GenerationRow,
    JobRow,
    db_epoch,
)
from service.storage.models import db_now as db_now
from service.storage.reads.jobs import JobView, get_job

JOB_STATUSES = ("queued", "running", "paused", "cancelled", "completed", "failed")
TERMINAL_STATUSES = ("cancelled", "completed", "failed")
CLAIMABLE_STATUSES = ("queued", "running")

# action -> (statuses it applies to, target status, statuses where it is a no-op)
TRANSITIONS: dict[str, tuple[tuple[str, ...], str, tuple[str, ...]]] = {
    "pause": (("queued", "running"), "paused", ("paused",)),
    "resume": (("paused", "failed"), "queued", ("queued", "running")),
    "cancel": (("queued", "running", "paused", "failed"), "cancelled", ("cancelled",)),
}


class Undo(Exception):
    """Raised inside `transaction` to roll it back without an error (e.g. a batch that must be
    redone one by one)."""


@contextmanager
def transaction(session: Session) -> Iterator[Session]:
    """The one place a write ends: commit when the block finishes (also by `return`), roll back when
    it raises, so no write is ever left half done in the session. Modelled on Optuna's
    `_create_scoped_session`, for a session the caller owns."""
    try:
        yield session
    except Undo:
        session.rollback()
        return
    except BaseException:
        session.rollback()
        raise
    try:
        session.commit()
    except BaseException:  # e.g. a unique key taken at flush: the caller sees the error, the session is clean
        session.rollback()
        raise


@contextmanager
def reading(session: Session) -> Iterator[Session]:
    """The one place a block that only reads ends: with a rollback, however it ends, so the session
    holds no snapshot or lock while its owner goes on (evaluating for minutes, streaming an export)."""
    try:
        yield session
    finally:
        session.rollback()


def dialect(session: Session) -> str:
    return session.get_bind().dialect.name


# --------------------------------------------------------------------------------------------- jobs


def create_job(session: Session, *, job: ValidJob, name: str | None = None) -> JobView:
    """Queue a new job for a validated spec (`validate_job`), recording the problem as it was built."""
    spec = job.spec
    now = db_now(session)
    row = JobRow(
        name=name,
        problem=spec.problem,
        spec=spec.model_dump(mode="json"),
        problem_description=job.description.stored(),
        status="queued",
        created_at=now,
        updated_at=now,
        generations_done=0,
        evaluations_done=0,
        claims=0,
    )
    with transaction(session):
        session.add(row)
    return JobView.from_row(row)


def set_status(session: Session, *, job_id: int, action: str) -> JobView:
    """pause | resume | cancel, atomically; IllegalTransition says why not (e.g. job completed)."""
    if action not in TRANSITIONS:
        raise ValueError(f"unknown action {action!r}; expected pause, resume or cancel")
    sources, target, noops = TRANSITIONS[action]
    values: dict[str, Any] = {"status": target, "updated_at": db_epoch()}
    if target == "cancelled":
        values["finished_at"] = db_epoch()
    if target == "queued":
        values["error"] = None
        values["finished_at"] = None
    with transaction(session):
        res = session.execute(update(JobRow).where(JobRow.id == job_id, JobRow.status.in_(sources)).values(**values))
    job = get_job(session, job_id=job_id)
    if res.rowcount == 1 or job.status in noops:
        return job
    raise IllegalTransition(f"cannot {action} job {job_id}: it is {job.status}")


def delete_job(session: Session, *, job_id: int) -> None:
    """Remove a finished job and everything stored for it."""
    job = get_job(session, job_id=job_id)
    if job.status not in TERMINAL_STATUSES + ("paused", "queued") or job.lease_owner is not None:
        raise IllegalTransition(f"cannot delete job {job_id}: it is {job.status}")
    with transaction(session):
        for model in (FrontGenomeRow, ArchiveRow, EvaluationWorkerRow, EvaluationRow, GenerationRow):
            session.execute(delete(model).where(model.job_id == job_id))
        session.execute(delete(JobRow).where(JobRow.id == job_id))


# -------------------------------------------------------------------------------------------- lease


def _lease_free(now: Any) -> Any:
    return or_(JobRow.lease_owner.is_(None), JobRow.lease_expires_at.is_(None), JobRow.lease_expires_at < now)


def claim_job(session: Session, *, owner: str, lease_seconds: float, job_id: int | None = None) -> JobView | None:
    """Take the lease of one claimable job (queued, or running with an expired lease), oldest first.

    The claim is one conditional UPDATE: of two runners racing for a job exactly one sees rowcount 1.
    On PostgreSQL candidates are picked with FOR UPDATE SKIP LOCKED so racers spread over jobs.
    """
    for _ in range(5):
        q = select(JobRow.id).where(JobRow.status.in_(CLAIMABLE_STATUSES), _lease_free(db_epoch()))
        if job_id is not None:
            q = q.where(JobRow.id == job_id)
        q = q.order_by(JobRow.id).limit(1)
        if dialect(session) == "postgresql":
            q = q.with_for_update(skip_locked=True)
        with transaction(session):
            candidate = session.execute(q).scalar_one_or_none()
            if candidate is None:
                raise Undo
            res = session.execute(
                update(JobRow)
                .where(JobRow.id == candidate, JobRow.status.in_(CLAIMABLE_STATUSES), _lease_free(db_epoch()))
                .values(
                    status="running",
                    lease_owner=owner,
                    lease_expires_at=db_epoch() + lease_seconds,
                    heartbeat_at=db_epoch(),
                    started_at=func.coalesce(JobRow.started_at, db_epoch()),
                    updated_at=db_epoch(),
                    claims=JobRow.claims + 1,
                )
            )
        if candidate is None:
            return None
        if res.rowcount == 1:
            return get_job(session, job_id=candidate)
    return None


def renew_lease(session: Session, *, job_id: int, owner: str, lease_seconds: float) -> str | None:
    """Extend the lease from the database's clock; returns the job's status, or None if not owned."""
    with transaction(session):
        res = session.execute(
            update(JobRow)
            .where(JobRow.id == job_id, JobRow.lease_owner == owner)
            .values(
                lease_expires_at=db_epoch() + lease_seconds,
                heartbeat_at=db_epoch(),
                status=case((JobRow.status == "queued", "running"), else_=JobRow.status),
            )
            .returning(JobRow.status)
        )
        status = res.scalar_one_or_none()
    return status


def release_job(
    session: Session, *, job_id: int, owner: str, status: str | None = None, error: str | None = None
) -> bool:
    """Give the lease up. `status` (completed/failed) applies only if the job is still running; with
    no status a running job goes back to queued so another runner can take it at once."""
    new_status = status or "queued"
    values: dict[str, Any] = {
        "lease_owner": None,
        "lease_expires_at": None,
        "updated_at": db_epoch(),
        "status": case((JobRow.status == "running", new_status), else_=JobRow.status),
    }
    if status in TERMINAL_STATUSES:
        values["finished_at"] = case((JobRow.status == "running", db_epoch()), else_=JobRow.finished_at)
    if error is not None:
        values["error"] = error
    with transaction(session):
        res = session.execute(update(JobRow).where(JobRow.id == job_id, JobRow.lease_owner == owner).values(**values))
    return res.rowcount == 1


def fence(session: Session, *, job_id: int, owner: str, extra: Any = None, **values: Any) -> bool:
    """Touch the job row only while `owner` holds an unexpired lease (first statement of a write)."""
    cond = [JobRow.id == job_id, JobRow.lease_owner == owner, JobRow.lease_expires_at > db_epoch()]
    if extra is not None:
        cond.append(extra)
    res = session.execute(update(JobRow).where(*cond).values(updated_at=db_epoch(), **values))
    return res.rowcount == 1
