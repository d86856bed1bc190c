"""Reads of committed generations: a population (genomes optional), its first front, a stream of all
of them for exports, the per-generation history, the objective-only reads hypervolume needs, the
Pareto archive, and everything as flat arrays.

A thesis-sized population is 1000 × 2407 float64 genes: 19 MB of blob and 46 MB of JSON. The
dashboard draws objectives and a few dozen genes, so a read can leave the genome blob in the
database (`with_x=False`); the offspring blob is never read here."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session, defer

from service.jobs import convergence
from service.jobs.description import ProblemDescription
from service.storage.arrays import unpack, unpack_kept
from service.storage.errors import JobNotFound
from service.storage.models import POPULATION_COLUMNS, ArchiveRow, GenerationRow, JobRow, stored
from service.storage.reads.jobs import get_job

COMMITTED = GenerationRow.state == "committed"


@dataclass(frozen=True)
class Population:
    """A committed generation's survivors. `X` is None when retention pruned its genomes or the read
    left them out; `genomes_stored` says which."""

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
    genomes_stored: bool

    def subset(self, mask: np.ndarray) -> Population:
        """The members selected by `mask` (e.g. the first front), with this generation's counters."""
        return replace(
            self, X=None if self.X is None else self.X[mask], F=self.F[mask], G=self.G[mask], CV=self.CV[mask],
            rank=self.rank[mask], crowding=self.crowding[mask], origin=self.origin[mask],
        )


def _population(row: GenerationRow, *, with_x: bool, genomes_stored: bool) -> Population:
    """The one place a committed generation row becomes a Population: F (n, n_obj), G (n, n_constr),
    CV, rank and crowding (n,), origin (n, 2). `with_x=False` leaves the (deferred) genome column
    unread: X is None."""
    a = {attr: unpack_kept(getattr(row, column)) for attr, column in POPULATION_COLUMNS.items() if attr != "X"}
    n = len(a["F"])
    return Population(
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
        genomes_stored=genomes_stored,
    )


def get_population(session: Session, *, job_id: int, gen: int | None = None, with_x: bool = True) -> Population:
    """Committed generation `gen` (default: the latest); its genomes only when `with_x`.
    JobNotFound if there is none such."""
    deferred = [defer(GenerationRow.offspring_x)] + ([] if with_x else [defer(GenerationRow.pop_x)])
    q = (
        select(GenerationRow, stored(GenerationRow.pop_x).label("has_x"))
        .options(*deferred)
        .where(GenerationRow.job_id == job_id, COMMITTED)
    )
    q = q.where(GenerationRow.gen == gen) if gen is not None else q.order_by(GenerationRow.gen.desc()).limit(1)
    found = session.execute(q).first()
    if found is None:
        get_job(session, job_id=job_id)
        raise JobNotFound(f"job {job_id} has no committed generation {gen if gen is not None else ''}".rstrip())
    row, has_x = found
    pop = _population(row, with_x=with_x, genomes_stored=bool(has_x))
    session.expunge(row)
    return pop


def pareto_front(session: Session, *, job_id: int, gen: int | None = None) -> Population:
    """The first non-dominated front (rank 0) of a committed generation, as a Population subset."""
    pop = get_population(session, job_id=job_id, gen=gen)
    return pop.subset(pop.rank == 0)


def iter_populations(session: Session, *, job_id: int) -> Iterator[Population]:
    """Every committed generation of a job, oldest first, streamed (X is None where pruned)."""
    rows = session.execute(
        select(GenerationRow)
        .options(defer(GenerationRow.offspring_x))  # not exported; 19 MB per keyframe at thesis size
        .where(GenerationRow.job_id == job_id, COMMITTED)
        .order_by(GenerationRow.gen)
        .execution_options(yield_per=20)
    ).scalars()
    for row in rows:
        yield _population(row, with_x=True, genomes_stored=row.pop_x is not None)
        session.expunge(row)


def generation_counters(session: Session, *, job_id: int, since_gen: int = 0) -> list[tuple[int, int]]:
    """(gen, n_eval) of every committed generation after `since_gen`: scalars only, no blobs."""
    rows = session.execute(
        select(GenerationRow.gen, GenerationRow.n_eval)
        .where(GenerationRow.job_id == job_id, COMMITTED, GenerationRow.gen > since_gen)
        .order_by(GenerationRow.gen)
    ).all()
    return [(int(r.gen), int(r.n_eval or 0)) for r in rows]


@dataclass(frozen=True)
class GenerationSummary:
    """One committed generation's counters, timings and the population's F, CV and rank (always
    kept, whatever retention prunes)."""

    gen: int
    n_eval: int | None
    committed_at: float | None
    wall_s: float | None
    eval_s: float | None
    overhead_s: float | None
    F: np.ndarray
    CV: np.ndarray
    rank: np.ndarray
    genomes_kept: bool


def history(
    session: Session, *, job_id: int, since_gen: int = 0, gens: Sequence[int] | None = None
) -> list[GenerationSummary]:
    """Every committed generation after `since_gen` (or only those in `gens`), oldest first."""
    get_job(session, job_id=job_id)
    where = [GenerationRow.job_id == job_id, COMMITTED, GenerationRow.gen > since_gen]
    if gens is not None:
        where.append(GenerationRow.gen.in_([int(g) for g in gens]))
    g = GenerationRow
    rows = session.execute(
        select(g.gen, g.n_eval, g.committed_at, g.wall_s, g.eval_s, g.overhead_s, g.pop_f, g.pop_cv, g.pop_rank,
               stored(g.pop_x).label("has_x"))
        .where(*where)
        .order_by(g.gen)
    ).all()
    return [
        GenerationSummary(gen=r.gen, n_eval=r.n_eval, committed_at=r.committed_at, wall_s=r.wall_s,
                          eval_s=r.eval_s, overhead_s=r.overhead_s, F=unpack_kept(r.pop_f), CV=unpack_kept(r.pop_cv),
                          rank=unpack_kept(r.pop_rank), genomes_kept=bool(r.has_x))
        for r in rows
    ]


@dataclass(frozen=True)
class StoredPoint:
    """One committed generation's counters, timings and the convergence point its commit stored
    (`convergence.decode_point`; None where none was stored: the history then scores F and CV itself)."""

    gen: int
    n_eval: int | None
    committed_at: float | None
    wall_s: float | None
    eval_s: float | None
    point: dict[str, Any] | None
    genomes_kept: bool


def history_points(session: Session, *, job_id: int, since_gen: int = 0,
                   gens: Sequence[int] | None = None) -> list[StoredPoint]:
    """Every committed generation after `since_gen` (or only those in `gens`), oldest first, without
    any population array: what a cold history reads. The caller has read the job already (a second
    read parses its problem description again, a few ms for a cpg-gru job), so a missing job is no
    error here: it has no rows."""
    g = GenerationRow
    where = [g.job_id == job_id, COMMITTED, g.gen > since_gen]
    if gens is not None:
        where.append(g.gen.in_([int(x) for x in gens]))
    rows = session.execute(
        select(g.gen, g.n_eval, g.committed_at, g.wall_s, g.eval_s, g.history_point, stored(g.pop_x).label("has_x"))
        .where(*where)
        .order_by(g.gen)
    ).all()
    return [StoredPoint(gen=r.gen, n_eval=r.n_eval, committed_at=r.committed_at, wall_s=r.wall_s, eval_s=r.eval_s,
                        point=None if r.history_point is None else _point(r.history_point),
                        genomes_kept=bool(r.has_x)) for r in rows]


def _point(blob: bytes) -> dict[str, Any]:
    return convergence.decode_point(unpack_kept(blob))


def generation_objectives(session: Session, *, job_id: int, gen: int) -> tuple[np.ndarray, np.ndarray] | None:
    """F and CV of committed generation `gen` (no genomes: cheap enough for every status poll)."""
    row = session.execute(
        select(GenerationRow.pop_f, GenerationRow.pop_cv).where(
            GenerationRow.job_id == job_id, GenerationRow.gen == gen, COMMITTED
        )
    ).one_or_none()
    if row is None:
        return None
    F, CV = unpack_kept(row.pop_f), unpack_kept(row.pop_cv)
    return F.reshape(len(F), -1), CV.reshape(-1)


def first_feasible_objectives(session: Session, *, job_id: int) -> tuple[int, np.ndarray, np.ndarray] | None:
    """(gen, F, CV) of the job's first committed generation with a feasible member, oldest first."""
    rows = session.execute(
        select(GenerationRow.gen, GenerationRow.pop_f, GenerationRow.pop_cv)
        .where(GenerationRow.job_id == job_id, COMMITTED)
        .order_by(GenerationRow.gen)
        .execution_options(yield_per=50)
    )
    for row in rows:
        CV = unpack_kept(row.pop_cv).reshape(-1)
        if np.any(CV <= 0.0):
            F = unpack_kept(row.pop_f)
            rows.close()
            return int(row.gen), F.reshape(len(F), -1), CV
    return None


def commit_reference(
    session: Session, *, job_id: int, gen: int, F: np.ndarray, CV: np.ndarray
) -> convergence.HVReference | None:
    """The hypervolume reference generation `gen` (objectives F, CV), about to commit, is scored
    against: the problem's own, else the first feasible generation's. Generations commit in order, so
    the previous generation's stored point carries the latter; only when that point is missing is the
    job's first feasible generation looked up."""
    problem = session.execute(select(JobRow.problem).where(JobRow.id == job_id)).scalar_one()
    if convergence.rule_for(problem) != convergence.FIRST_GEN_RULE:
        stored_description = session.execute(
            select(JobRow.problem_description).where(JobRow.id == job_id)).scalar_one()
        return convergence.static_reference(problem, ProblemDescription.from_stored(stored_description))
    previous = None
    if gen > 1:
        point = session.execute(
            select(GenerationRow.history_point).where(GenerationRow.job_id == job_id, GenerationRow.gen == gen - 1,
                                                      COMMITTED)).scalar_one_or_none()
        if point is not None:
            previous = convergence.stored_reference(_point(point))
        else:
            first = first_feasible_objectives(session, job_id=job_id)
            previous = None if first is None else convergence.reference_from_population(first[1], first[2])
    return convergence.next_reference(None, previous, F, CV)


@dataclass(frozen=True)
class ArchiveMembers:
    """The bounded Pareto archive: keys (m, 2) of the members' evaluations, X, F, G."""

    keys: np.ndarray
    X: np.ndarray
    F: np.ndarray
    G: np.ndarray

    def arrays(self) -> dict[str, np.ndarray]:
        return {"keys": self.keys, "X": self.X, "F": self.F, "G": self.G}


def archive(session: Session, *, job_id: int) -> ArchiveMembers:
    rows = (
        session.execute(select(ArchiveRow).where(ArchiveRow.job_id == job_id).order_by(ArchiveRow.gen, ArchiveRow.idx))
        .scalars()
        .all()
    )
    d = get_job(session, job_id=job_id).description
    return ArchiveMembers(
        keys=np.array([(r.gen, r.idx) for r in rows], dtype=np.int64).reshape(-1, 2),
        X=np.array([unpack(r.x) for r in rows], dtype=np.float64).reshape(len(rows), d.n_var),
        F=np.array([unpack(r.f) for r in rows], dtype=np.float64).reshape(len(rows), d.n_obj),
        G=np.array([unpack(r.g) for r in rows], dtype=np.float64).reshape(len(rows), d.n_constr),
    )


def export_arrays(session: Session, *, job_id: int) -> dict[str, np.ndarray | None]:
    """Everything committed as flat arrays: every generation's objectives, the latest population with
    genomes, and the Pareto archive."""
    rows = history(session, job_id=job_id)
    out: dict[str, np.ndarray | None] = {}
    if rows:
        out["history_gen"] = np.concatenate([np.full(len(r.F), r.gen) for r in rows])
        out["history_F"] = np.vstack([r.F for r in rows])
        out["history_CV"] = np.vstack([r.CV for r in rows]).reshape(-1)
        out["history_rank"] = np.concatenate([r.rank for r in rows])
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
    out.update({f"archive_{k}": v for k, v in archive(session, job_id=job_id).arrays().items()})
    return out
