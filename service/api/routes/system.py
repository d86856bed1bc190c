"""Service endpoints: health, Prometheus metrics, and the problems a job can use."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import APIRouter, HTTPException, Path, Query, Request
from fastapi.responses import PlainTextResponse
from prometheus_client import CollectorRegistry, generate_latest
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, Metric
from sqlalchemy import text

from catgait_core.problems.registry import PROBLEM_NAMES, ROLLOUT_PROBLEMS
from service import telemetry
from service.api import catalogue
from service.api.deps import SessionDep
from service.api.errors import R422
from service.api.hypervolume import rule_for
from service.api.schemas import (
    ConstraintInfo,
    ErrorOut,
    HealthOut,
    ObjectiveInfo,
    ProblemOption,
    ProblemOut,
    StatusesOut,
    TransitionOut,
)
from service.storage import reads
from service.storage.repository import JOB_STATUSES, TERMINAL_STATUSES, TRANSITIONS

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


class _JobTable:
    """The jobs-table metrics of one scrape, as a prometheus_client collector (one row per job is
    read, never the evaluations table)."""

    def __init__(self, by_status: dict[str, int], totals: dict[str, int]) -> None:
        self.by_status, self.totals = by_status, totals

    def collect(self) -> Iterator[Metric]:
        jobs = GaugeMetricFamily("catgait_jobs", "Jobs by status.", labels=["status"])
        for s in JOB_STATUSES:
            jobs.add_metric([s], self.by_status.get(s, 0))
        yield jobs
        yield CounterMetricFamily("catgait_evaluations_total",
                                  "Evaluations counted by NSGA-II in committed generations, all jobs.",
                                  value=self.totals["evaluations"])
        yield CounterMetricFamily("catgait_generations_committed_total", "Committed generations, all jobs.",
                                  value=self.totals["generations"])


@router.get("/metrics", response_class=PlainTextResponse, responses={200: {"content": {PROMETHEUS: {}}}})
def metrics(session: SessionDep) -> PlainTextResponse:
    """Prometheus text format. From the jobs table (one row per job, never the evaluations table):
    jobs by status, evaluations and generations committed; from this process's runner, counted as
    they happen (`service.telemetry`): results by status and worker, failures, evaluation
    latency per problem, generation commit time."""
    scrape = CollectorRegistry(auto_describe=True)
    scrape.register(_JobTable(reads.jobs_by_status(session), reads.job_totals(session)))
    body = generate_latest(scrape) + telemetry.render()
    return PlainTextResponse(body, media_type=PROMETHEUS)


@router.get("/api/problems", response_model=list[ProblemOut], tags=["jobs"], responses=R422)
def problems(
    brief: Annotated[bool, Query(description="names, rollout and hypervolume rule only (no problem is built)")] = False,
) -> list[ProblemOut]:
    """Problems a job spec may name: their `problem_config` options (type, default, bounds, meaning,
    unit), objectives (label, unit, display sign), constraints, metric units, hypervolume rule."""
    if brief:
        return [ProblemOut(name=n, rollout=n in ROLLOUT_PROBLEMS, hypervolume_rule=rule_for(n)) for n in PROBLEM_NAMES]
    return [_problem_entry(n) for n in PROBLEM_NAMES]


@router.get("/api/problems/{name}", response_model=ProblemOut, tags=["jobs"],
            responses={404: {"model": ErrorOut, "description": "unknown problem"}, **R422})
def problem(name: Annotated[str, Path(max_length=64)]) -> ProblemOut:
    """One problem of the catalogue (as in `GET /api/problems`)."""
    if name not in PROBLEM_NAMES:
        raise HTTPException(404, detail=f"unknown problem {name!r}; known problems: {', '.join(PROBLEM_NAMES)}")
    return _problem_entry(name)


@router.get("/api/job-statuses", response_model=StatusesOut, tags=["jobs"])
def job_statuses() -> StatusesOut:
    """The job status machine: statuses, terminal ones, and which action moves which status where."""
    return StatusesOut(
        statuses=list(JOB_STATUSES), terminal=list(TERMINAL_STATUSES),
        transitions=[
            TransitionOut(action=a, from_statuses=list(src), to=dst) for a, (src, dst, _) in TRANSITIONS.items()
        ],
    )


def _problem_entry(name: str) -> ProblemOut:
    """The full catalogue entry of one problem (builds it once: cpg-gru imports PyTorch, seconds)."""
    d = catalogue.description(name)
    rollout = name in ROLLOUT_PROBLEMS
    return ProblemOut(
        name=name, rollout=rollout, hypervolume_rule=rule_for(name), n_var=len(d.get("xl", [])),
        options=[ProblemOption(**o) for o in catalogue.options(name)],
        objectives=[ObjectiveInfo(**o) for o in catalogue.objectives(list(d["objective_names"]))],
        constraints=[ConstraintInfo(**c) for c in catalogue.constraints(list(d["constraint_names"]))],
        metric_units=catalogue.METRIC_UNITS if rollout else {},
    )
