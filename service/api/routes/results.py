"""Results of a job, all from committed generations: populations, first fronts, convergence history,
single individuals. Generations are numbered from 1 (the initial population)."""

from __future__ import annotations

from typing import Annotated

import numpy as np
from fastapi import APIRouter, Path, Query
from fastapi.exceptions import RequestValidationError

from service.api.deps import CacheNs, SessionDep
from service.api.errors import R409_FIG16, READ
from service.api.routes.jobs import JobId
from service.api.schemas import (
    INT32_MAX,
    EvaluationsOut,
    Fig16Out,
    Fig16Run,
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
    parse_genes,
    population_out,
    retention_note,
)
from service.api.views.fig16 import fig16_runs
from service.storage import reads

router = APIRouter(prefix="/api/jobs/{job_id}", tags=["results"])
Gen = Annotated[int, Path(ge=1, le=INT32_MAX, description="generation (1 = initial population)")]


WithGenomes = Annotated[
    bool,
    Query(description="false: leave the genomes out (objectives, ranks and origins only); a thesis-sized "
                      "population's genomes are 46 MB of JSON, its objectives a few kB"),
]
Genes = Annotated[
    str | None,
    Query(pattern=r"^\d{1,9}(-\d{1,9})?(,\d{1,9}(-\d{1,9})?)*$", max_length=20_000,
          description="only these genome columns, in this order: indices from 0 and inclusive ranges, e.g. 0-59,100"),
]
# The query parameters, named once like the path ones: the route signatures then read as what each
# route takes, not as repeated bounds.
Offset = Annotated[int, Query(ge=0, le=INT32_MAX, description="first population position returned")]
Limit = Annotated[int | None, Query(ge=1, le=INT32_MAX, description="at most this many rows (default: all)")]
LatestGen = Annotated[int | None, Query(ge=1, le=INT32_MAX, description="default: the latest")]
Since = Annotated[int, Query(ge=1, le=INT32_MAX, description="only generations >= since")]
MaxPoints = Annotated[
    int | None, Query(ge=2, le=100_000, description="downsample: at most this many generations, evenly spread")
]


def _genes(job: reads.JobView, genes: str | None) -> np.ndarray | None:
    """The parsed `genes` selection, or a 422 naming the query parameter."""
    try:
        return parse_genes(genes, job.description.n_var)
    except ValueError as exc:
        raise RequestValidationError(
            [{"loc": ("query", "genes"), "msg": str(exc), "type": "value_error", "input": genes}]
        ) from None


def _population(session: SessionDep, ns: str, job_id: int, generation: int | None, genomes: bool, genes: str | None,
                *, front: bool) -> PopulationOut:
    """A committed population, or (`front`) its first front, with the genome options of the request."""
    job = reads.get_job(session, job_id=job_id)
    cols = _genes(job, genes)
    pop = reads.get_population(session, job_id=job_id, gen=generation, with_x=genomes)
    positions = first_front_positions(pop) if front else None
    return population_out(session, job, pop, ns, positions, with_genomes=genomes, genes=cols)


@router.get("/generations/{generation}", response_model=PopulationOut, responses=READ)
def get_generation(
    job_id: JobId, generation: Gen, session: SessionDep, ns: CacheNs, genomes: WithGenomes = True, genes: Genes = None
) -> PopulationOut:
    """The population of a committed generation: objectives, constraints, rank, crowding and origin
    always; genomes unless retention pruned them (then `genomes` is null and `genome_note` says why)
    or `genomes=false`; `genes=` keeps only some genome columns."""
    return _population(session, ns, job_id, generation, genomes, genes, front=False)


@router.get("/generations/{generation}/genomes", response_model=GenomesOut, responses=READ)
def get_generation_genomes(
    job_id: JobId, generation: Gen, session: SessionDep, offset: Offset = 0, limit: Limit = None, genes: Genes = None
) -> GenomesOut:
    """Just the genomes of a committed generation, optionally a page of rows (`offset`, `limit`:
    only those rows are read) and some columns (`genes`); 404 naming the retention policy if pruned."""
    job = reads.get_job(session, job_id=job_id)
    cols = _genes(job, genes)
    stop = INT32_MAX if limit is None else offset + limit
    got = reads.genome_rows(session, job_id=job_id, gen=generation, start=offset, stop=stop)
    if got is None:
        reads.get_population(session, job_id=job_id, gen=generation, with_x=False)  # 404 if not committed
        raise GenomesPruned(retention_note(job, generation))
    X, total = got
    if cols is not None:
        X = X[:, cols]
    d = job.description
    return GenomesOut(job_id=job_id, generation=generation, var_names=list(d.var_names),
                      genomes=X.tolist(), offset=offset, total=total,
                      gene_indices=None if cols is None else [int(i) for i in cols])


@router.get("/pareto", response_model=PopulationOut, responses=READ)
def get_pareto(
    job_id: JobId, session: SessionDep, ns: CacheNs, generation: LatestGen = None, genomes: WithGenomes = True,
    genes: Genes = None,
) -> PopulationOut:
    """The first front (rank 0, as NSGA-II ranked the population) of a committed generation;
    `genomes` and `genes` as for the population."""
    return _population(session, ns, job_id, generation, genomes, genes, front=True)


@router.get("/history", response_model=HistoryOut, responses=READ)
def get_history(
    job_id: JobId, session: SessionDep, ns: CacheNs, since: Since = 1, max_points: MaxPoints = None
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
def get_generation_members(
    job_id: JobId,
    generation: Gen,
    session: SessionDep,
    metrics: Annotated[
        str | None,
        Query(pattern=r"^[A-Za-z0-9_.]{1,100}(,[A-Za-z0-9_.]{1,100})*$", max_length=5000,
              description="only these metrics of each member, comma-separated (default: all of them)"),
    ] = None,
) -> MembersOut:
    """Every member of a committed generation with its evaluation's metrics, status, worker and
    duration (one request for a table of the population, not one per individual)."""
    job = reads.get_job(session, job_id=job_id)
    pop = reads.get_population(session, job_id=job_id, gen=generation, with_x=False)
    return members_out(session, job, pop, None if metrics is None else metrics.split(","))


@router.get("/evaluations", response_model=EvaluationsOut, responses=READ)
def get_evaluations(job_id: JobId, session: SessionDep) -> EvaluationsOut:
    """Failed evaluations and those dispatched more than once (lost worker, quarantine), and per-worker
    throughput over the whole job."""
    return evaluations_out(session, job_id)


@router.get("/fig16", response_model=Fig16Out, responses={**READ, **R409_FIG16})
def get_fig16(job_id: JobId, session: SessionDep) -> Fig16Out:
    """Thesis Fig. 16 of a cpg-gru job: commanded and achieved speed over the trial and the realised
    gait, for the seeded initialised genome (generation 1, member 0) and the feasible member of the
    latest generation with the lowest speed error, as their rollouts stored them (nothing re-run).
    409 for a job that is not a cpg-gru job seeded with an initialised genome."""
    gen, runs = fig16_runs(session, job_id=job_id)
    return Fig16Out(job_id=job_id, generation=gen, runs=[Fig16Run(**r) for r in runs])
