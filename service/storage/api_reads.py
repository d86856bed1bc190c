"""Read-only queries the REST API needs beyond `repository` and `queries`: counts for pagination and
/metrics (jobs table only), light objective-only reads for hypervolume, and a streaming walk over committed generations
for exports. They read only what is committed (a generation row in state `committed` is immutable,
except that retention may null its genome blob, which every caller here expects)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
from sqlalchemy import case, func, select
from sqlalchemy.orm import Session, defer

from service.storage import queries
from service.storage.arrays import MAX_HEADER, parse_header, unpack
from service.storage.models import EvaluationRow, FrontGenomeRow, GenerationRow, JobRow
from service.storage.queries import Population

_COMMITTED = GenerationRow.state == "committed"


def count_jobs(session: Session, *, status: str | None = None) -> int:
    q = select(func.count()).select_from(JobRow)
    if status is not None:
        q = q.where(JobRow.status == status)
    return int(session.execute(q).scalar_one())


def jobs_by_status(session: Session) -> dict[str, int]:
    rows = session.execute(select(JobRow.status, func.count()).group_by(JobRow.status)).all()
    return {str(status): int(n) for status, n in rows}


def job_totals(session: Session) -> dict[str, int]:
    """Committed generations and NSGA-II-counted evaluations summed over all jobs."""
    row = session.execute(
        select(func.coalesce(func.sum(JobRow.generations_done), 0), func.coalesce(func.sum(JobRow.evaluations_done), 0))
    ).one()
    return {"generations": int(row[0]), "evaluations": int(row[1])}


def generation_objectives(session: Session, *, job_id: int, gen: int) -> tuple[np.ndarray, np.ndarray] | None:
    """F and CV of committed generation `gen` (no genomes: cheap enough for every status poll)."""
    row = session.execute(
        select(GenerationRow.pop_f, GenerationRow.pop_cv).where(
            GenerationRow.job_id == job_id, GenerationRow.gen == gen, _COMMITTED
        )
    ).one_or_none()
    if row is None:
        return None
    F, CV = unpack(row.pop_f), unpack(row.pop_cv)
    return F.reshape(len(F), -1), CV.reshape(-1)


def first_feasible_objectives(session: Session, *, job_id: int) -> tuple[int, np.ndarray, np.ndarray] | None:
    """(gen, F, CV) of the job's first committed generation with a feasible member, oldest first."""
    rows = session.execute(
        select(GenerationRow.gen, GenerationRow.pop_f, GenerationRow.pop_cv)
        .where(GenerationRow.job_id == job_id, _COMMITTED)
        .order_by(GenerationRow.gen)
        .execution_options(yield_per=50)
    )
    for row in rows:
        CV = unpack(row.pop_cv).reshape(-1)
        if np.any(CV <= 0.0):
            F = unpack(row.pop_f)
            rows.close()
            return int(row.gen), F.reshape(len(F), -1), CV
    return None


def iter_populations(session: Session, *, job_id: int) -> Iterator[Population]:
    """Every committed generation of a job, oldest first, streamed (X is None where pruned)."""
    rows = session.execute(
        select(GenerationRow)
        .options(defer(GenerationRow.offspring_x))  # not exported; 19 MB per keyframe at thesis size
        .where(GenerationRow.job_id == job_id, _COMMITTED)
        .order_by(GenerationRow.gen)
        .execution_options(yield_per=20)
    ).scalars()
    for row in rows:
        yield Population.from_row(row)
        session.expunge(row)


class MemberEvaluation(NamedTuple):
    """What a population's members table shows of each member's evaluation."""

    status: str
    metrics: dict[str, Any] | None
    duration_s: float | None
    worker: str | None
    attempts: int


def evaluations_by_key(session: Session, *, job_id: int, keys: np.ndarray) -> dict[tuple[int, int], MemberEvaluation]:
    """The evaluations of the (generation, index) pairs in `keys` (a population's origin), one query
    per origin generation (a population holds members from a handful of generations). Only the
    columns the members table shows are read: whole ORM rows took twice as long for a population of
    1000 (211 vs 98 ms on a 2000-generation SQLite job)."""
    keys = np.asarray(keys, dtype=np.int64).reshape(-1, 2)
    out: dict[tuple[int, int], MemberEvaluation] = {}
    cols = (EvaluationRow.gen, EvaluationRow.idx, EvaluationRow.status, EvaluationRow.metrics,
            EvaluationRow.duration_s, EvaluationRow.worker, EvaluationRow.attempts)
    for gen in np.unique(keys[:, 0]):
        idx = [int(i) for i in keys[keys[:, 0] == gen, 1]]
        rows = session.execute(
            select(*cols).where(EvaluationRow.job_id == job_id, EvaluationRow.gen == int(gen),
                                EvaluationRow.idx.in_(idx))
        )
        out.update({(int(r.gen), int(r.idx)): MemberEvaluation(r.status, r.metrics, r.duration_s, r.worker,
                                                              int(r.attempts or 0)) for r in rows})
    return out


def _gens(lo: int | None, hi: int | None) -> list[object]:
    """Conditions for generations lo < gen <= hi (either end open when None): a range of the
    evaluations table's primary key, so a slice of a 2-million-row job costs only its own rows."""
    cond: list[object] = []
    if lo is not None:
        cond.append(EvaluationRow.gen > lo)
    if hi is not None:
        cond.append(EvaluationRow.gen <= hi)
    return cond


def failed_evaluations(session: Session, *, job_id: int, limit: int = 200, gen_lo: int | None = None,
                       gen_hi: int | None = None) -> list[EvaluationRow]:
    """Evaluations of a job (in generations gen_lo < gen <= gen_hi when given) that failed after the
    evaluator's retries, or were dispatched more than once (a lost worker, a quarantined genome),
    newest first."""
    return list(
        session.scalars(
            select(EvaluationRow)
            .where(EvaluationRow.job_id == job_id, *_gens(gen_lo, gen_hi),
                   (EvaluationRow.status == "failed") | (EvaluationRow.dispatches > 1))
            .order_by(EvaluationRow.gen.desc(), EvaluationRow.idx)
            .limit(limit)
        )
    )


def evaluation_counts(session: Session, *, job_id: int, gen_lo: int | None = None,
                      gen_hi: int | None = None) -> dict[str, int]:
    """Stored evaluations by status (in generations gen_lo < gen <= gen_hi when given)."""
    rows = session.execute(
        select(EvaluationRow.status, func.count())
        .where(EvaluationRow.job_id == job_id, *_gens(gen_lo, gen_hi))
        .group_by(EvaluationRow.status)
    ).all()
    return {str(k): int(v) for k, v in rows}


def oldest_pending_gen(session: Session, *, job_id: int, gen_lo: int | None, gen_hi: int | None) -> int | None:
    """The oldest generation in gen_lo < gen <= gen_hi with an evaluation still pending, if any."""
    got = session.execute(
        select(func.min(EvaluationRow.gen)).where(
            EvaluationRow.job_id == job_id, *_gens(gen_lo, gen_hi), EvaluationRow.status == "pending")
    ).scalar_one_or_none()
    return None if got is None else int(got)


def worker_throughput(session: Session, *, job_id: int, gen_lo: int | None = None,
                      gen_hi: int | None = None) -> list[dict[str, object]]:
    """Per worker: evaluations done and failed, summed and mean evaluation seconds (from the stored
    per-result durations, so it covers the whole job, committed or not), in generations
    gen_lo < gen <= gen_hi when given."""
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
    return [
        {"worker": w, "evaluations": int(n), "failed": int(nf or 0), "busy_s": float(busy or 0.0),
         "first_at": first, "last_at": last}
        for w, n, nf, busy, first, last in rows
    ]


def _job_filter(q: str | None, status: str | None) -> list[object]:
    cond: list[object] = []
    if status is not None:
        cond.append(JobRow.status == status)
    if q:
        escaped = q.lower().replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
        like = "%" + escaped + "%"
        cond.append(func.lower(func.coalesce(JobRow.name, "")).like(like, escape="\\")
                    | func.lower(JobRow.problem).like(like, escape="\\"))
    return cond


def search_jobs(session: Session, *, q: str | None, status: str | None, limit: int, offset: int) -> list[JobRow]:
    """Jobs whose name or problem contains `q` (case-insensitive), optionally of one status, newest first."""
    query = select(JobRow).where(*_job_filter(q, status)).order_by(JobRow.id.desc()).limit(limit).offset(offset)
    return list(session.scalars(query.execution_options(populate_existing=True)))


def count_search(session: Session, *, q: str | None, status: str | None) -> int:
    return int(session.execute(select(func.count()).select_from(JobRow).where(*_job_filter(q, status))).scalar_one())


# ------------------------------------------------------------------ populations, genomes optional
# A thesis-sized population is 1000 × 2407 float64 genes: 19 MB of blob and 46 MB of JSON. The
# dashboard draws objectives and a few dozen genes, so a read can leave the genome blob in the
# database (`with_x=False`), or take only some of its rows (`genome_rows`).


def population(session: Session, *, job_id: int, gen: int | None, with_x: bool = True) -> tuple[Population, bool]:
    """(committed generation `gen` (default: the latest), whether its genomes are stored). The
    offspring blob is never read; the population's genome blob only when `with_x` (else X is None)."""
    deferred = [defer(GenerationRow.offspring_x)] + ([] if with_x else [defer(GenerationRow.pop_x)])
    q = (
        select(GenerationRow, GenerationRow.pop_x.is_not(None).label("has_x"))
        .options(*deferred)
        .where(GenerationRow.job_id == job_id, _COMMITTED)
    )
    q = q.where(GenerationRow.gen == gen) if gen is not None else q.order_by(GenerationRow.gen.desc()).limit(1)
    found = session.execute(q).first()
    if found is None:
        return queries.get_population(session, job_id=job_id, gen=gen), True  # raises the usual 404
    row, has_x = found
    pop = Population.from_row(row, with_x=with_x)
    session.expunge(row)
    return pop, bool(has_x)


def genome_rows(session: Session, *, job_id: int, gen: int, start: int, stop: int) -> tuple[np.ndarray, int] | None:
    """(rows start..stop-1 of generation `gen`'s population genomes, number of rows), reading only
    those rows' bytes; None where retention pruned them (or the generation is not committed)."""
    where = (GenerationRow.job_id == job_id, GenerationRow.gen == gen, _COMMITTED)
    head = session.execute(select(func.substr(GenerationRow.pop_x, 1, MAX_HEADER)).where(*where)).scalar_one_or_none()
    if head is None:
        return None
    dtype, shape, offset = parse_header(bytes(head))
    if len(shape) != 2:  # not the (n, n_var) layout every writer uses: read it whole
        whole = unpack(session.execute(select(GenerationRow.pop_x).where(*where)).scalar_one())
        assert whole is not None
        whole = whole.reshape(len(whole), -1)
        return whole[start:stop], len(whole)
    n, width = shape[0], shape[1] * dtype.itemsize
    start, stop = min(start, n), min(stop, n)
    if stop <= start:
        return np.empty((0, shape[1])), n
    data = session.execute(
        select(func.substr(GenerationRow.pop_x, offset + start * width + 1, (stop - start) * width)).where(*where)
    ).scalar_one()
    rows = np.frombuffer(bytes(data), dtype=dtype).astype(dtype.newbyteorder("="), copy=True)
    return rows.reshape(stop - start, shape[1]), n


def front_genomes_stored(session: Session, *, job_id: int, keys: np.ndarray) -> int:
    """How many of the evaluations `keys` ((generation, index) rows) have a kept first-front genome
    (counted, not read: a front of a thesis-sized job holds megabytes of genomes)."""
    keys = np.asarray(keys, dtype=np.int64).reshape(-1, 2)
    total = 0
    for gen in np.unique(keys[:, 0]):
        idx = [int(i) for i in keys[keys[:, 0] == gen, 1]]
        total += int(session.execute(
            select(func.count()).select_from(FrontGenomeRow).where(
                FrontGenomeRow.job_id == job_id, FrontGenomeRow.gen == int(gen), FrontGenomeRow.idx.in_(idx)
            )
        ).scalar_one())
    return total
