"""Jobs: submit, list, inspect, and pause / resume / cancel."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Body, Path, Query, status

from service.api.deps import Authorized, CacheNs, SessionDep, SettingsDep
from service.api.errors import R400, R409, READ, WRITE
from service.api.schemas import INT32_MAX, JobCreate, JobOut, JobPage, JobStatus
from service.api.views import job_out
from service.storage import reads
from service.storage import repository as repo

router = APIRouter(prefix="/api/jobs", tags=["jobs"])
JobId = Annotated[int, Path(ge=1, le=INT32_MAX, description="job id")]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=JobOut, dependencies=[Authorized],
             responses={**WRITE, **R400})
def submit_job(body: Annotated[JobCreate, Body()], session: SessionDep, settings: SettingsDep, ns: CacheNs) -> JobOut:
    """Queue a new job. The spec is validated completely (including that its problem can be built from
    its config) before anything is written; a rejected spec leaves the database untouched."""
    job = repo.create_job(session, job=body.validated(default_keep_every_k=settings.keep_every_k), name=body.name)
    return job_out(session, job.id, ns)


@router.get("", response_model=JobPage, responses=READ)
def list_jobs(
    session: SessionDep,
    ns: CacheNs,
    limit: Annotated[int, Query(ge=1, le=200)] = 20,
    offset: Annotated[int, Query(ge=0, le=INT32_MAX)] = 0,
    job_status: Annotated[JobStatus | None, Query(alias="status")] = None,
    q: Annotated[str | None, Query(max_length=200, description="name or problem contains this (any case)")] = None,
) -> JobPage:
    """Jobs newest first, `limit` per page; `status` and `q` (search in name and problem) filter."""
    rows = reads.list_jobs(session, status=job_status, q=q, limit=limit, offset=offset)
    total = reads.count_jobs(session, status=job_status, q=q)
    return JobPage(items=[job_out(session, r.id, ns) for r in rows], total=total, limit=limit, offset=offset)


@router.get("/{job_id}", response_model=JobOut, responses=READ)
def get_job(job_id: JobId, session: SessionDep, ns: CacheNs) -> JobOut:
    """Status and progress: generation, evaluations, evaluations/s, ETA, current hypervolume."""
    return job_out(session, job_id, ns)


def _transition(action: Literal["pause", "resume", "cancel"], job_id: int, session: SessionDep, ns: str) -> JobOut:
    repo.set_status(session, job_id=job_id, action=action)
    return job_out(session, job_id, ns)


@router.post("/{job_id}/pause", response_model=JobOut, dependencies=[Authorized], responses={**WRITE, **R409})
def pause_job(job_id: JobId, session: SessionDep, ns: CacheNs) -> JobOut:
    """Stop after the evaluation in progress; what is stored stays and `resume` continues exactly."""
    return _transition("pause", job_id, session, ns)


@router.post("/{job_id}/resume", response_model=JobOut, dependencies=[Authorized], responses={**WRITE, **R409})
def resume_job(job_id: JobId, session: SessionDep, ns: CacheNs) -> JobOut:
    """Queue a paused (or failed) job again; 409 for a cancelled or completed one."""
    return _transition("resume", job_id, session, ns)


@router.post("/{job_id}/cancel", response_model=JobOut, dependencies=[Authorized], responses={**WRITE, **R409})
def cancel_job(job_id: JobId, session: SessionDep, ns: CacheNs) -> JobOut:
    """End the job for good; its committed generations stay readable and exportable."""
    return _transition("cancel", job_id, session, ns)
