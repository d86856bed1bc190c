"""Service endpoints: health, Prometheus metrics, and the problems a job can use."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.responses import PlainTextResponse
from sqlalchemy import text

from service.api.deps import SessionDep
from service.api.errors import R422
from service.api.hypervolume import rule_for
from service.api.schemas import ErrorOut, HealthOut, ProblemOut, StatusesOut
from service.runner import telemetry
from service.runner.spec import ROLLOUT_PROBLEMS
from service.storage import api_reads
from service.storage.repository import JOB_STATUSES

router = APIRouter(tags=["system"])
PROMETHEUS = "text/plain; version=0.0.4; charset=utf-8"


@router.get("/healthz", response_model=HealthOut, responses={503: {"description": "database unreachable"}})
def healthz(request: Request, session: SessionDep) -> HealthOut:
    """200 when the database answers; reports its schema revision."""
    try:
        session.execute(text("SELECT 1"))
        rev = session.execute(text("SELECT version_num FROM alembic_version")).scalar_one_or_none()
    except Exception as exc:  # noqa: BLE001 - health is a yes/no with a reason
        raise HTTPException(503, detail=f"database unreachable: {type(exc).__name__}") from None
    return HealthOut(status="ok", database=session.get_bind().dialect.name, schema_revision=rev)


def _metric(lines: list[str], name: str, kind: str, help_: str, samples: list[tuple[str, float]]) -> None:
    lines += [f"# HELP {name} {help_}", f"# TYPE {name} {kind}"]
    lines += [f"{name}{labels} {value:g}" for labels, value in samples]


@router.get("/metrics", response_class=PlainTextResponse, responses={200: {"content": {PROMETHEUS: {}}}})
def metrics(session: SessionDep) -> PlainTextResponse:
    """Prometheus text format. From the jobs table (one row per job, never the evaluations table):
    jobs by status, evaluations and generations committed; from this process's runner, counted as
    they happen (`service.runner.telemetry`): results by status and worker, failures, evaluation
    latency per problem, generation commit time."""
    by_status = api_reads.jobs_by_status(session)
    totals = api_reads.job_totals(session)
    lines: list[str] = []
    _metric(lines, "catgait_jobs", "gauge", "Jobs by status.",
            [(f'{{status="{s}"}}', by_status.get(s, 0)) for s in JOB_STATUSES])
    _metric(lines, "catgait_evaluations_total", "counter",
            "Evaluations counted by NSGA-II in committed generations, all jobs.", [("", totals["evaluations"])])
    _metric(lines, "catgait_generations_committed_total", "counter", "Committed generations, all jobs.",
            [("", totals["generations"])])
    body = "\n".join(lines) + "\n" + telemetry.render().decode()
    return PlainTextResponse(body, media_type=PROMETHEUS)


@router.get("/api/problems", response_model=list[ProblemOut], tags=["jobs"], responses=R422)
def problems(
    brief: Annotated[bool, Query(description="names, rollout and hypervolume rule only (no problem is built)")] = False,
) -> list[ProblemOut]:
    """Problems a job spec may name: their `problem_config` options (type, default, bounds, meaning,
    unit), objectives (label, unit, display sign), constraints, metric units, hypervolume rule."""
    from service.api.catalogue import problem_catalogue

    return problem_catalogue(rule_for, ROLLOUT_PROBLEMS, brief=brief)


@router.get("/api/problems/{name}", response_model=ProblemOut, tags=["jobs"],
            responses={404: {"model": ErrorOut, "description": "unknown problem"}, **R422})
def problem(name: Annotated[str, Path(max_length=64)]) -> ProblemOut:
    """One problem of the catalogue (as in `GET /api/problems`)."""
    from catgait_core.problems.registry import PROBLEM_NAMES
    from service.api.catalogue import problem_entry

    if name not in PROBLEM_NAMES:
        raise HTTPException(404, detail=f"unknown problem {name!r}; known problems: {', '.join(PROBLEM_NAMES)}")
    return problem_entry(name, rule_for, ROLLOUT_PROBLEMS)


@router.get("/api/job-statuses", response_model=StatusesOut, tags=["jobs"])
def job_statuses() -> StatusesOut:
    """The job status machine: statuses, terminal ones, and which action moves which status where."""
    from service.api.catalogue import status_machine

    return status_machine()
