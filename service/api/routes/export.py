"""Export everything committed for a job as CSV, JSON or NPZ (see service.api.export for layouts)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request
from fastapi.responses import StreamingResponse

from service.api.deps import SessionDep
from service.api.errors import READ
from service.api.export import EXPORTERS, MEDIA_TYPES, ExportFormat
from service.api.routes.jobs import JobId
from service.storage import reads
from service.storage import repository as repo

router = APIRouter(prefix="/api/jobs/{job_id}", tags=["export"])


@router.get(
    "/export",
    response_class=StreamingResponse,
    responses={**READ, 200: {"description": "the export file", "content": {m: {} for m in MEDIA_TYPES.values()}}},
)
def export_job(
    job_id: JobId,
    request: Request,
    session: SessionDep,
    format: Annotated[ExportFormat, Query(description="csv, json or npz")] = "json",  # noqa: A002 - API name
) -> StreamingResponse:
    """One row per member of every committed generation (+ job and Pareto archive in JSON/NPZ)."""
    with repo.reading(session):  # the export streams from sessions of its own: hold nothing here
        job = reads.get_job(session, job_id=job_id)
    body = EXPORTERS[format](request.app.state.sessions, job_id)
    filename = f"catgait-job-{job.id}.{format}"
    return StreamingResponse(
        body, media_type=MEDIA_TYPES[format], headers={"Content-Disposition": f'attachment; filename="{filename}"'}
    )
