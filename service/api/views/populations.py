"""A committed population (or its first front) and its members as the API returns them."""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session

from service.api.hypervolume import generation_hv
from service.api.schemas import (
    MemberOut,
    MembersOut,
    Origin,
    PopulationOut,
)
from service.api.views.common import as_rows, finite_or_none, retention_note
from service.storage import reads
from service.storage.reads import JobView


def population_out(
    session: Session,
    job: JobView,
    pop: reads.Population,
    cache_ns: str,
    positions: np.ndarray | None = None,
    *,
    with_genomes: bool = True,
    genes: np.ndarray | None = None,
) -> PopulationOut:
    """`pop` (or its members at `positions`) as the API returns it. `with_genomes=False`: no genomes
    (`pop.X` may then be None although they are stored: `pop.genomes_stored` says whether they are);
    `genes`: only these genome columns, in this order."""
    d = job.description
    n_all = len(pop.F)
    sel = np.arange(n_all) if positions is None else np.asarray(positions, dtype=np.int64)
    F = pop.F.reshape(n_all, -1)
    CV = pop.CV.reshape(-1)
    hv = generation_hv(session, job, pop.gen, cache_ns, F=F, CV=CV)  # of the whole population
    n = len(sel)
    X = None if pop.X is None else pop.X.reshape(n_all, -1)[sel]
    origin = pop.origin.reshape(n_all, 2)[sel]
    retained = pop.genomes_stored
    if not retained and n and positions is not None:  # a pruned generation's front: its genomes are kept
        if with_genomes:
            kept = reads.front_genomes(session, job_id=job.id, keys=origin)
            if len(kept) == n:
                X = np.array([kept[(int(g), int(i))] for g, i in origin], dtype=np.float64).reshape(n, -1)
                retained = True
        else:
            retained = reads.front_genomes_stored(session, job_id=job.id, keys=origin) == n
    if X is not None and genes is not None:
        X = X[:, genes]
    if not with_genomes:
        X = None
    note = None
    if X is None:
        note = OMITTED_NOTE if retained and not with_genomes else retention_note(job, pop.gen)
    return PopulationOut(
        job_id=job.id,
        generation=pop.gen,
        size=n,
        positions=[int(i) for i in sel],
        objective_names=list(d.objective_names),
        constraint_names=list(d.constraint_names),
        var_names=list(d.var_names),
        genomes=None if X is None else as_rows(X, n),
        genomes_retained=retained,
        genome_note=note,
        gene_indices=None if genes is None or X is None else [int(i) for i in genes],
        objectives=as_rows(F[sel], n),
        constraints=as_rows(pop.G.reshape(n_all, -1)[sel], n),
        cv=[float(v) for v in CV[sel]],
        rank=[int(v) for v in pop.rank.reshape(-1)[sel]],
        crowding=finite_or_none(pop.crowding.reshape(-1)[sel]),
        origin=[Origin(generation=int(g), index=int(i)) for g, i in origin],
        evaluations=pop.n_eval,
        committed_at=pop.committed_at,
        wall_s=pop.wall_s,
        hypervolume=hv,
    )


OMITTED_NOTE = "genomes left out at the request's asking (genomes=false); genomes_retained says whether they are stored"


def parse_genes(text: str | None, n_var: int) -> np.ndarray | None:
    """Gene columns from `i,j,a-b` (indices from 0, ranges inclusive), in the order given; None for
    all. ValueError naming the first index outside 0..n_var-1 (the format is checked by the route)."""
    if text is None:
        return None
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        a, b = int(lo), int(hi or lo)
        if b < a:
            raise ValueError(f"gene range {part} is empty (write the lower index first)")
        if b >= n_var:
            raise ValueError(f"gene index {b} is out of range: genomes of this problem have {n_var} genes "
                             f"(0..{n_var - 1})")
        out.extend(range(a, b + 1))
        if len(out) > 100_000:
            raise ValueError("at most 100000 gene indices")
    return np.asarray(out, dtype=np.int64)


def first_front_positions(pop: reads.Population) -> np.ndarray:
    return np.flatnonzero(pop.rank.reshape(-1) == 0)


def members_out(
    session: Session, job: JobView, pop: reads.Population, metric_keys: list[str] | None = None
) -> MembersOut:
    """Every member with its evaluation; `metric_keys`: only these metrics (a cpg-gru rollout's
    metrics hold a 2 kB speed trace, 2.8 MB for a population of 1000; the table shows four numbers)."""
    d = job.description
    n = len(pop.F)
    origin = pop.origin.reshape(n, 2)
    evals = reads.evaluations_by_key(session, job_id=job.id, keys=origin, metric_keys=metric_keys)
    F, G, CV = pop.F.reshape(n, -1), pop.G.reshape(n, -1), pop.CV.reshape(-1)
    crowd = finite_or_none(pop.crowding.reshape(-1))
    members = []
    for k in range(n):
        g, i = int(origin[k, 0]), int(origin[k, 1])
        ev = evals.get((g, i))
        members.append(MemberOut(
            position=k, generation=g, index=i, objectives=[float(v) for v in F[k]],
            constraints=[float(v) for v in G[k]], cv=float(CV[k]), rank=int(pop.rank.reshape(-1)[k]),
            crowding=crowd[k], status=ev.status if ev is not None else "done",
            metrics=reads.pick_metrics(ev.metrics, None) if ev is not None else {},
            duration_s=ev.duration_s if ev is not None else None, worker=ev.worker if ev is not None else None,
            attempts=ev.attempts if ev is not None else 0,
        ))
    return MembersOut(job_id=job.id, generation=pop.gen, objective_names=list(d.objective_names),
                      constraint_names=list(d.constraint_names), members=members)
