"""Reads of the evaluations table: one individual, a population's members, and the aggregates the
evaluations card and the storage budget need (counts, problems, per-worker throughput, bytes).

Ranges of generations are given as gen_lo < gen <= gen_hi (either end open when None): a range of
the evaluations table's primary key, so a slice of a 2-million-row job costs only its own rows."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from service.storage.arrays import unpack
from service.storage.errors import JobNotFound
from service.storage.models import (
    ArchiveRow,
    EvaluationRow,
    EvaluationWorkerRow,
    FrontGenomeRow,
    GenerationRow,
    problem_evaluation,
    stored,
)
from service.storage.reads.genomes import find_genome
from service.storage.reads.jobs import get_job
from service.storage.reads.metrics import idx_in, picked_metrics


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


@dataclass(frozen=True)
class MemberEvaluation:
    """What a population's members table shows of each member's evaluation."""

    status: str
    metrics: dict[str, Any] | None  # only the asked ones (already picked) if `metric_keys` was given
    duration_s: float | None
    worker: str | None
    attempts: int


@dataclass(frozen=True)
class ProblemEvaluation:
    """An evaluation that failed after the evaluator's retries or was dispatched more than once."""

    gen: int
    idx: int
    status: str
    attempts: int
    dispatches: int
    error: str | None
    worker: str | None


@dataclass(frozen=True)
class WorkerThroughput:
    """One worker's share of a range of generations (from the stored per-result durations)."""

    worker: str | None
    evaluations: int
    failed: int
    busy_s: float
    first_at: float | None
    last_at: float | None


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
        x=find_genome(session, job_id=job_id, gen=gen, index=index),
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


def has_evaluation(session: Session, *, job_id: int, gen: int, index: int) -> bool:
    """Whether evaluation (gen, index) of the job exists (a key lookup, no blobs)."""
    return session.execute(select(EvaluationRow.status).where(
        EvaluationRow.job_id == job_id, EvaluationRow.gen == gen, EvaluationRow.idx == index)).first() is not None


def evaluations_by_key(
    session: Session, *, job_id: int, keys: np.ndarray, metric_keys: Sequence[str] | None = None
) -> dict[tuple[int, int], MemberEvaluation]:
    """The evaluations of the (generation, index) pairs in `keys` (a population's origin), one query
    per origin generation (a population holds members from a handful of generations). Only the
    columns the members table shows are read: whole ORM rows took twice as long for a population of
    1000 (211 vs 98 ms on a 2000-generation SQLite job). With `metric_keys` each member's metrics are
    only those (`pick_metrics`), extracted by the database (`reads.metrics`): decoding every whole
    metrics document was most of what remained."""
    keys = np.asarray(keys, dtype=np.int64).reshape(-1, 2)
    out: dict[tuple[int, int], MemberEvaluation] = {}
    e = EvaluationRow
    cols = (e.gen, e.idx, e.status, e.duration_s, e.worker, e.attempts)
    for gen in np.unique(keys[:, 0]):
        idx = [int(i) for i in keys[keys[:, 0] == gen, 1]]
        where = (e.job_id == job_id, e.gen == int(gen), idx_in(session, e.idx, idx))
        if metric_keys is None:
            rows = session.execute(select(*cols, e.metrics).where(*where))
            out.update({(int(r.gen), int(r.idx)): MemberEvaluation(r.status, r.metrics, r.duration_s, r.worker,
                                                                  int(r.attempts or 0)) for r in rows})
            continue
        picked = picked_metrics(session, job_id=job_id, gen=int(gen), indices=idx, keys=metric_keys)
        rows = session.execute(select(*cols).where(*where))
        out.update({(int(r.gen), int(r.idx)): MemberEvaluation(r.status, picked[int(r.idx)], r.duration_s, r.worker,
                                                              int(r.attempts or 0)) for r in rows})
    return out


def _gens(lo: int | None, hi: int | None) -> list[Any]:
    cond: list[Any] = []
    if lo is not None:
        cond.append(EvaluationRow.gen > lo)
    if hi is not None:
        cond.append(EvaluationRow.gen <= hi)
    return cond


def failed_evaluations(session: Session, *, job_id: int, limit: int = 200, gen_lo: int | None = None,
                       gen_hi: int | None = None) -> list[ProblemEvaluation]:
    """Evaluations of a job that failed after the evaluator's retries, or were dispatched more than
    once (a lost worker, a quarantined genome), newest first. Read from the partial index of exactly
    these rows: first the generation of the `limit`-th newest (index entries only), then the rows
    from that generation on, so a job with many of them costs about `limit` rows, not all of them."""
    e = EvaluationRow
    where = (e.job_id == job_id, *_gens(gen_lo, gen_hi), problem_evaluation())
    oldest = session.execute(
        select(e.gen).where(*where).order_by(e.gen.desc()).offset(limit - 1).limit(1)
    ).scalar_one_or_none() if limit > 0 else None
    rows = session.execute(
        select(e.gen, e.idx, e.status, e.attempts, e.dispatches, e.error, e.worker)
        .where(*where, *(() if oldest is None else (e.gen >= oldest,)))
        .order_by(e.gen.desc(), e.idx)
        .limit(limit)
    )
    return [ProblemEvaluation(gen=r.gen, idx=r.idx, status=r.status, attempts=r.attempts, dispatches=r.dispatches,
                              error=r.error, worker=r.worker) for r in rows]


def evaluation_counts(session: Session, *, job_id: int, gen_lo: int | None = None,
                      gen_hi: int | None = None) -> dict[str, int]:
    """Stored evaluations by status."""
    rows = session.execute(
        select(EvaluationRow.status, func.count())
        .where(EvaluationRow.job_id == job_id, *_gens(gen_lo, gen_hi))
        .group_by(EvaluationRow.status)
    ).all()
    return {str(k): int(v) for k, v in rows}


def worker_throughput(session: Session, *, job_id: int, gen_lo: int | None = None,
                      gen_hi: int | None = None) -> list[WorkerThroughput]:
    """Per worker: evaluations done and failed, summed evaluation seconds, first and last result
    (covers the whole job, committed or not)."""
    rows = session.execute(
        select(
            EvaluationRow.worker,
            func.count(),
            func.sum(case((EvaluationRow.status == "failed", 1), else_=0)),
            func.coalesce(func.sum(EvaluationRow.duration_s), 0.0),
            func.min(EvaluationRow.finished_at),
            func.max(EvaluationRow.finished_at),
        )
        .where(EvaluationRow.job_id == job_id, EvaluationRow.status != "pending", *_gens(gen_lo, gen_hi))
        .group_by(EvaluationRow.worker)
        .order_by(EvaluationRow.worker)
    ).all()
    return [WorkerThroughput(worker=w, evaluations=int(n), failed=int(nf or 0), busy_s=float(busy or 0.0),
                             first_at=first, last_at=last) for w, n, nf, busy, first, last in rows]


def final_worker_throughput(session: Session, *, job_id: int) -> list[WorkerThroughput]:
    """`worker_throughput` over generations 1..the job's `evaluations_final_gen`, as the commits
    stored it (a row per worker, whatever the number of evaluations)."""
    t = EvaluationWorkerRow
    rows = session.execute(
        select(t.no_worker, t.worker, t.evaluations, t.failed, t.busy_s, t.first_at, t.last_at)
        .where(t.job_id == job_id).order_by(t.no_worker, t.worker)
    ).all()
    return [WorkerThroughput(worker=None if r.no_worker else r.worker, evaluations=int(r.evaluations),
                             failed=int(r.failed), busy_s=float(r.busy_s), first_at=r.first_at, last_at=r.last_at)
            for r in rows]


def storage_stats(session: Session, *, job_id: int) -> dict[str, int]:
    """Rows and blob bytes stored for a job (for the retention test and the storage budget)."""

    def total(*cols: Any) -> int:
        q = [select(func.coalesce(func.sum(func.length(c)), 0)).where(c.class_.job_id == job_id) for c in cols]
        return int(sum(session.execute(one).scalar_one() for one in q))

    def count(model: Any, *where: Any) -> int:
        return int(session.execute(select(func.count()).where(model.job_id == job_id, *where)).scalar_one())

    g, e, a = GenerationRow, EvaluationRow, ArchiveRow
    gen_cols = (g.offspring_x, g.pop_x, g.pop_f, g.pop_g, g.pop_cv, g.pop_rank, g.pop_crowding, g.pop_origin)
    return {
        "generations": count(g),
        "generations_with_x": count(g, stored(g.pop_x)),
        "offspring_with_x": count(g, stored(g.offspring_x)),
        "evaluations": count(e),
        "archive": count(a),
        "genome_bytes": total(g.offspring_x, g.pop_x),
        "generation_bytes": total(*gen_cols),
        "evaluation_bytes": total(e.f, e.g),
        "archive_bytes": total(a.x, a.f, a.g),
        "front_genomes": count(FrontGenomeRow),
        "front_genome_bytes": total(FrontGenomeRow.x),
    }
