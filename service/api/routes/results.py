"""Results of a job, all from committed generations: populations, first fronts, convergence history,
single individuals. Generations are numbered from 1 (the initial population)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query

from service.api.deps import CacheNs, SessionDep
from service.api.errors import READ
from service.api.routes.jobs import JobId
from service.api.schemas import (
    INT32_MAX,
    EvaluationsOut,
    GenomesOut,
    HistoryOut,
    IndividualOut,
    MembersOut,
    PopulationOut,
)
from service.api.views import (
    GenomesPruned,
    evaluations_out,
    first_front_positions,
    history_out,
    individual_out,
    members_out,
    population_out,
    retention_note,
)
from service.storage import queries
from service.storage import repository as repo

router = APIRouter(prefix="/api/jobs/{job_id}", tags=["results"])
Gen = Annotated[int, Path(ge=1, le=INT32_MAX, description="generation (1 = initial population)")]


@router.get("/generations/{generation}", response_model=PopulationOut, responses=READ)
def get_generation(job_id: JobId, generation: Gen, session: SessionDep, ns: CacheNs) -> PopulationOut:
    """The population of a committed generation: objectives, constraints, rank, crowding and origin
    always; genomes unless retention pruned them (then `genomes` is null and `genome_note` says why)."""
    job = repo.get_job(session, job_id=job_id)
    pop = queries.get_population(session, job_id=job_id, gen=generation)
    return population_out(session, job, pop, ns)


@router.get("/generations/{generation}/genomes", response_model=GenomesOut, responses=READ)
def get_generation_genomes(job_id: JobId, generation: Gen, session: SessionDep) -> GenomesOut:
    """Just the genomes of a committed generation; 404 naming the retention policy if pruned."""
    job = repo.get_job(session, job_id=job_id)
    pop = queries.get_population(session, job_id=job_id, gen=generation)
    if pop.X is None:
        raise GenomesPruned(retention_note(job, generation))
    d = job.description
    return GenomesOut(job_id=job_id, generation=generation, var_names=list(d.var_names),
                      genomes=pop.X.reshape(len(pop.F), -1).tolist())


@router.get("/pareto", response_model=PopulationOut, responses=READ)
def get_pareto(
    job_id: JobId,
    session: SessionDep,
    ns: CacheNs,
    generation: Annotated[int | None, Query(ge=1, le=INT32_MAX, description="default: the latest")] = None,
) -> PopulationOut:
    """The first front (rank 0, as NSGA-II ranked the population) of a committed generation."""
    job = repo.get_job(session, job_id=job_id)
    pop = queries.get_population(session, job_id=job_id, gen=generation)
    return population_out(session, job, pop, ns, positions=first_front_positions(pop))


@router.get("/history", response_model=HistoryOut, responses=READ)
def get_history(
    job_id: JobId,
    session: SessionDep,
    ns: CacheNs,
    since: Annotated[int, Query(ge=1, le=INT32_MAX, description="only generations >= since")] = 1,
    max_points: Annotated[
        int | None, Query(ge=2, le=100_000, description="downsample: at most this many generations, evenly spread")
    ] = None,
) -> HistoryOut:
    """Per committed generation: hypervolume, best and top 10/20/50 % of each objective (see
    `statistic`), evaluations and wall time; poll with `since` to fetch only new generations, and
    give `max_points` to get an evenly spread subset (always the first and the latest)."""
    return history_out(session, job_id, ns, since=since, max_points=max_points)


@router.get("/individuals/{generation}/{index}", response_model=IndividualOut, responses=READ)
def get_individual(
    job_id: JobId,
    generation: Gen,
    index: Annotated[int, Path(ge=0, le=INT32_MAX, description="offspring index within its generation")],
    session: SessionDep,
) -> IndividualOut:
    """One evaluation (as referenced by a population's `origin`): genome, objectives, constraints,
    metrics, attempts, worker. The genome is null (with `genome_note`) if retention pruned it."""
    return individual_out(session, job_id, generation, index)


@router.get("/generations/{generation}/members", response_model=MembersOut, responses=READ)
def get_generation_members(job_id: JobId, generation: Gen, session: SessionDep) -> MembersOut:
    """Every member of a committed generation with its evaluation's metrics, status, worker and
    duration (one request for a table of the population, not one per individual)."""
    job = repo.get_job(session, job_id=job_id)
    pop = queries.get_population(session, job_id=job_id, gen=generation)
    return members_out(session, job, pop)


@router.get("/evaluations", response_model=EvaluationsOut, responses=READ)
def get_evaluations(job_id: JobId, session: SessionDep) -> EvaluationsOut:
    """Failed evaluations and those dispatched more than once (lost worker, quarantine), and per-worker
    throughput over the whole job."""
    repo.get_job(session, job_id=job_id)
    return evaluations_out(session, job_id)
