"""Read-only views for the API, the CLI and exports: what is committed, never what is in flight
(except the explicitly labelled progress of the pending generation)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.storage.arrays import MAX_HEADER, parse_header, unpack
from service.storage.models import (
    POPULATION_COLUMNS,
    ArchiveRow,
    EvaluationRow,
    FrontGenomeRow,
    GenerationRow,
    JobRow,
)
from service.storage.repository import JobNotFound, db_now, get_job, job_spec


@dataclass(frozen=True)
class JobProgress:
    job: JobRow
    generations_total: int
    generations_done: int
    evaluations_done: int  # counted by NSGA-II up to the last committed generation
    pending_generation: int | None  # generation being evaluated (offspring stored, not committed)
    pending_done: int  # results already stored for it
    pending_total: int
    evals_per_s: float | None  # over the last (up to) 10 committed generations
    eta_s: float | None
    lease_remaining_s: float | None  # by the database clock


@dataclass(frozen=True)
class Population:
    """A committed generation's survivors. `X` is None when retention pruned its genomes."""

    gen: int
    X: np.ndarray | None
    F: np.ndarray
    G: np.ndarray
    CV: np.ndarray
    rank: np.ndarray
    crowding: np.ndarray
    origin: np.ndarray  # (n, 2): generation and index of each member's evaluation
    n_eval: int
    committed_at: float
    wall_s: float | None
    eval_s: float | None
    overhead_s: float | None

    @classmethod
    def from_row(cls, row: GenerationRow, *, with_x: bool = True) -> Population:
        """The one place a committed generation row becomes a Population: F (n, n_obj), G (n, n_constr),
        CV, rank and crowding (n,), origin (n, 2). `with_x=False` leaves the (maybe deferred, 19 MB at
        thesis size) genome column unread: X is None."""
        a = {attr: unpack(getattr(row, column)) for attr, column in POPULATION_COLUMNS.items() if attr != "X"}
        n = len(a["F"])
        return cls(
            gen=row.gen,
            X=unpack(row.pop_x) if with_x else None,
            F=a["F"].reshape(n, -1),
            G=a["G"].reshape(n, -1),
            CV=a["CV"].reshape(-1),
            rank=a["rank"].reshape(-1),
            crowding=a["crowding"].reshape(-1),
            origin=a["origin"].reshape(n, 2),
            n_eval=int(row.n_eval or 0),
            committed_at=float(row.committed_at or 0.0),
            wall_s=row.wall_s,
            eval_s=row.eval_s,
            overhead_s=row.overhead_s,
        )

    def subset(self, mask: np.ndarray) -> Population:
        """The members selected by `mask` (e.g. the first front), with this generation's counters."""
        return replace(
            self, X=None if self.X is None else self.X[mask], F=self.F[mask], G=self.G[mask], CV=self.CV[mask],
            rank=self.rank[mask], crowding=self.crowding[mask], origin=self.origin[mask],
        )


@dataclass(frozen=True)
class Individual:
    gen: int
    index: int
    x: np.ndarray | None  # None if retention pruned it and it is in no kept population/archive
    f: np.ndarray | None
    g: np.ndarray | None
    status: str
    metrics: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    attempts: int = 0
    dispatches: int = 0
    duration_s: float | None = None
    worker: str | None = None


def job_progress(session: Session, *, job_id: int) -> JobProgress:
    job = get_job(session, job_id=job_id)
    total = job_spec(job).generations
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


def get_population(session: Session, *, job_id: int, gen: int | None = None) -> Population:
    """Committed generation `gen` (default: the latest). JobNotFound if there is none such."""
    q = select(GenerationRow).where(GenerationRow.job_id == job_id, GenerationRow.state == "committed")
    q = q.where(GenerationRow.gen == gen) if gen is not None else q.order_by(GenerationRow.gen.desc()).limit(1)
    row = session.scalars(q).first()
    if row is None:
        get_job(session, job_id=job_id)
        raise JobNotFound(f"job {job_id} has no committed generation {gen if gen is not None else ''}".rstrip())
    return Population.from_row(row)


def pareto_front(session: Session, *, job_id: int, gen: int | None = None) -> Population:
    """The first non-dominated front (rank 0) of a committed generation, as a Population subset."""
    pop = get_population(session, job_id=job_id, gen=gen)
    return pop.subset(pop.rank == 0)


def generation_counters(session: Session, *, job_id: int, since_gen: int = 0) -> list[tuple[int, int]]:
    """(gen, n_eval) of every committed generation after `since_gen`: scalars only, no blobs."""
    rows = session.execute(
        select(GenerationRow.gen, GenerationRow.n_eval)
        .where(GenerationRow.job_id == job_id, GenerationRow.state == "committed", GenerationRow.gen > since_gen)
        .order_by(GenerationRow.gen)
    ).all()
    return [(int(r.gen), int(r.n_eval or 0)) for r in rows]


def history(
    session: Session, *, job_id: int, since_gen: int = 0, gens: Sequence[int] | None = None
) -> list[dict[str, Any]]:
    """Per committed generation (after `since_gen`, or only those in `gens`): counters, timings, and
    the population's F, CV and rank (always kept)."""
    get_job(session, job_id=job_id)
    where = [GenerationRow.job_id == job_id, GenerationRow.state == "committed", GenerationRow.gen > since_gen]
    if gens is not None:
        where.append(GenerationRow.gen.in_([int(g) for g in gens]))
    rows = session.execute(
        select(
            GenerationRow.gen,
            GenerationRow.n_eval,
            GenerationRow.committed_at,
            GenerationRow.wall_s,
            GenerationRow.eval_s,
            GenerationRow.overhead_s,
            GenerationRow.pop_f,
            GenerationRow.pop_cv,
            GenerationRow.pop_rank,
            GenerationRow.keep_genomes,
            GenerationRow.pop_x.is_not(None).label("has_x"),
        )
        .where(*where)
        .order_by(GenerationRow.gen)
    ).all()
    return [
        {
            "gen": r.gen,
            "n_eval": r.n_eval,
            "committed_at": r.committed_at,
            "wall_s": r.wall_s,
            "eval_s": r.eval_s,
            "overhead_s": r.overhead_s,
            "F": unpack(r.pop_f),
            "CV": unpack(r.pop_cv),
            "rank": unpack(r.pop_rank),
            "genomes_kept": bool(r.has_x),
        }
        for r in rows
    ]


def archive(session: Session, *, job_id: int) -> dict[str, np.ndarray]:
    """The bounded Pareto archive: keys (m, 2), X, F, G."""
    rows = (
        session.execute(select(ArchiveRow).where(ArchiveRow.job_id == job_id).order_by(ArchiveRow.gen, ArchiveRow.idx))
        .scalars()
        .all()
    )
    job = get_job(session, job_id=job_id)
    d = job.description
    n_var, n_obj, n_con = d.n_var, d.n_obj, d.n_constr
    return {
        "keys": np.array([(r.gen, r.idx) for r in rows], dtype=np.int64).reshape(-1, 2),
        "X": np.array([unpack(r.x) for r in rows], dtype=np.float64).reshape(len(rows), n_var),
        "F": np.array([unpack(r.f) for r in rows], dtype=np.float64).reshape(len(rows), n_obj),
        "G": np.array([unpack(r.g) for r in rows], dtype=np.float64).reshape(len(rows), n_con),
    }


def _blob_row(session: Session, column: Any, job_id: int, gen: int, index: int) -> np.ndarray | None:
    """Row `index` of a 2-D blob column of generation `gen`, reading only that row's bytes (a
    population of 1000 × 2407 genes is 19 MB; one genome is 19 kB). None where the blob is pruned."""
    where = (GenerationRow.job_id == job_id, GenerationRow.gen == gen)
    head = session.execute(select(func.substr(column, 1, MAX_HEADER)).where(*where)).scalar_one_or_none()
    if head is None:
        return None
    dtype, shape, offset = parse_header(bytes(head))
    if len(shape) != 2 or not 0 <= index < shape[0]:
        whole = unpack(session.execute(select(column).where(*where)).scalar_one())
        return None if whole is None else whole[index]
    width = shape[1] * dtype.itemsize
    data = session.execute(select(func.substr(column, offset + index * width + 1, width)).where(*where)).scalar_one()
    return np.frombuffer(bytes(data), dtype=dtype).astype(dtype.newbyteorder("="), copy=True)


def _find_genome(session: Session, job_id: int, gen: int, index: int) -> np.ndarray | None:
    off = _blob_row(session, GenerationRow.offspring_x, job_id, gen, index)
    if off is not None:
        return off
    a = session.execute(
        select(ArchiveRow.x).where(ArchiveRow.job_id == job_id, ArchiveRow.gen == gen, ArchiveRow.idx == index)
    ).scalar_one_or_none()
    if a is not None:
        return unpack(a)
    front = session.execute(
        select(FrontGenomeRow.x).where(
            FrontGenomeRow.job_id == job_id, FrontGenomeRow.gen == gen, FrontGenomeRow.idx == index
        )
    ).scalar_one_or_none()
    if front is not None:
        return unpack(front)
    # origins first (16 B per member), the genomes (19 MB for pop 1000 x 2407) only of the one that holds it
    for row in session.execute(
        select(GenerationRow.gen, GenerationRow.pop_origin)
        .where(GenerationRow.job_id == job_id, GenerationRow.gen >= gen, GenerationRow.pop_x.is_not(None))
        .order_by(GenerationRow.gen)
    ):
        origin = unpack(row.pop_origin)
        hit = np.flatnonzero((origin[:, 0] == gen) & (origin[:, 1] == index))
        if len(hit):
            return _blob_row(session, GenerationRow.pop_x, job_id, row.gen, int(hit[0]))
    return None


def get_individual(session: Session, *, job_id: int, gen: int, index: int) -> Individual:
    """One evaluated individual with its metrics and (if retained anywhere) its genome."""
    job_id, gen, index = int(job_id), int(gen), int(index)
    row = session.get(EvaluationRow, (job_id, gen, index))
    if row is None:
        get_job(session, job_id=job_id)
        raise JobNotFound(f"job {job_id} has no individual {index} in generation {gen}")
    return Individual(
        gen=gen,
        index=index,
        x=_find_genome(session, job_id, gen, index),
        f=unpack(row.f),
        g=unpack(row.g),
        status=row.status,
        metrics=dict(row.metrics or {}),
        error=row.error,
        attempts=row.attempts,
        dispatches=row.dispatches,
        duration_s=row.duration_s,
        worker=row.worker,
    )


def export_arrays(session: Session, *, job_id: int) -> dict[str, np.ndarray]:
    """Everything committed as flat arrays (for NPZ/CSV/JSON export): every generation's objectives,
    the latest population with genomes, and the Pareto archive."""
    rows = history(session, job_id=job_id)
    out: dict[str, np.ndarray] = {}
    if rows:
        out["history_gen"] = np.concatenate([np.full(len(r["F"]), r["gen"]) for r in rows])
        out["history_F"] = np.vstack([r["F"] for r in rows])
        out["history_CV"] = np.vstack([r["CV"] for r in rows]).reshape(-1)
        out["history_rank"] = np.concatenate([r["rank"] for r in rows])
        pop = get_population(session, job_id=job_id)
        out.update(
            final_gen=np.array(pop.gen),
            final_X=pop.X,
            final_F=pop.F,
            final_G=pop.G,
            final_CV=pop.CV,
            final_rank=pop.rank,
            final_crowding=pop.crowding,
            final_origin=pop.origin,
        )
    arch = archive(session, job_id=job_id)
    out.update({f"archive_{k}": v for k, v in arch.items()})
    return out


def storage_stats(session: Session, *, job_id: int) -> dict[str, int]:
    """Rows and blob bytes stored for a job (for the retention test and the storage budget)."""

    def total(*cols: Any) -> int:
        q = [select(func.coalesce(func.sum(func.length(c)), 0)).where(c.class_.job_id == job_id) for c in cols]
        return int(sum(session.execute(one).scalar_one() for one in q))

    g, e, a = GenerationRow, EvaluationRow, ArchiveRow
    gen_cols = (g.offspring_x, g.pop_x, g.pop_f, g.pop_g, g.pop_cv, g.pop_rank, g.pop_crowding, g.pop_origin)
    return {
        "generations": session.execute(select(func.count()).where(g.job_id == job_id)).scalar_one(),
        "generations_with_x": session.execute(
            select(func.count()).where(g.job_id == job_id, g.pop_x.is_not(None))
        ).scalar_one(),
        "offspring_with_x": session.execute(
            select(func.count()).where(g.job_id == job_id, g.offspring_x.is_not(None))
        ).scalar_one(),
        "evaluations": session.execute(select(func.count()).where(e.job_id == job_id)).scalar_one(),
        "archive": session.execute(select(func.count()).where(a.job_id == job_id)).scalar_one(),
        "genome_bytes": total(*(c for c in (g.offspring_x, g.pop_x))),
        "generation_bytes": total(*gen_cols),
        "evaluation_bytes": total(e.f, e.g),
        "archive_bytes": total(a.x, a.f, a.g),
        "front_genomes": session.execute(select(func.count()).where(FrontGenomeRow.job_id == job_id)).scalar_one(),
        "front_genome_bytes": total(FrontGenomeRow.x),
    }


def front_genomes(session: Session, *, job_id: int, keys: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
    """Kept first-front genomes of the evaluations `keys` ((generation, index) rows), where stored."""
    keys = np.asarray(keys, dtype=np.int64).reshape(-1, 2)
    out: dict[tuple[int, int], np.ndarray] = {}
    for gen in np.unique(keys[:, 0]):
        idx = [int(i) for i in keys[keys[:, 0] == gen, 1]]
        rows = session.execute(
            select(FrontGenomeRow.gen, FrontGenomeRow.idx, FrontGenomeRow.x).where(
                FrontGenomeRow.job_id == job_id, FrontGenomeRow.gen == int(gen), FrontGenomeRow.idx.in_(idx)
            )
        )
        out.update({(int(r.gen), int(r.idx)): unpack(r.x) for r in rows})
    return out
