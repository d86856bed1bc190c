"""What the lease holder reads to go on with a job: the state of the newest committed generation,
the Pareto archive's objectives, the results already stored for a generation, and the genomes of
offspring still in flight (steady-state). Typed values only, like every read."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.jobs.state import AlgorithmState
from service.storage.arrays import rng_state_from_json, unpack, unpack_kept
from service.storage.errors import StorageError
from service.storage.models import ArchiveRow, EvaluationRow, GenerationRow, population_arrays


@dataclass(frozen=True)
class StoredResult:
    """A completed evaluation as stored (the authoritative value for `tell`)."""

    index: int
    status: str  # done | failed
    f: np.ndarray
    g: np.ndarray
    error: str | None


def load_results(session: Session, *, job_id: int, gen: int) -> dict[int, StoredResult]:
    """The completed (done or failed) evaluations of one generation, by index."""
    rows = session.execute(
        select(EvaluationRow.idx, EvaluationRow.status, EvaluationRow.f, EvaluationRow.g, EvaluationRow.error).where(
            EvaluationRow.job_id == job_id, EvaluationRow.gen == gen, EvaluationRow.status != "pending"
        )
    ).all()
    return {r.idx: StoredResult(index=r.idx, status=r.status, f=unpack_kept(r.f), g=unpack_kept(r.g), error=r.error)
            for r in rows}


def _state_from_row(row: GenerationRow) -> AlgorithmState:
    return AlgorithmState(
        gen=row.gen,
        **population_arrays(row),
        rng_state=rng_state_from_json(row.rng_state or "{}"),
        n_iter=int(row.n_iter or 0),
        n_eval=int(row.n_eval or 0),
    )


def load_latest_generation(session: Session, *, job_id: int) -> AlgorithmState | None:
    """The state of the newest committed generation (what a resumed runner continues from)."""
    row = session.scalars(
        select(GenerationRow)
        .where(GenerationRow.job_id == job_id, GenerationRow.state == "committed")
        .order_by(GenerationRow.gen.desc())
        .limit(1)
        .execution_options(populate_existing=True)
    ).first()
    if row is None:
        return None
    if row.pop_x is None:
        raise StorageError(f"job {job_id}: latest generation {row.gen} lost its genomes")
    return _state_from_row(row)


def last_stored_generation(session: Session, *, job_id: int) -> int:
    """The newest generation row in any state, 0 if none: while the lease is held, no other process
    stores a later one, so the offspring of later steps need no check against a stored copy."""
    return int(session.scalar(select(func.coalesce(func.max(GenerationRow.gen), 0)).where(
        GenerationRow.job_id == job_id)) or 0)


def load_archive_objectives(session: Session, *, job_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Archive keys (m, 2), F (m, n_obj) and G (m, n_constr), ordered by key (no genomes)."""
    rows = session.execute(
        select(ArchiveRow.gen, ArchiveRow.idx, ArchiveRow.f, ArchiveRow.g)
        .where(ArchiveRow.job_id == job_id)
        .order_by(ArchiveRow.gen, ArchiveRow.idx)
    ).all()
    keys = np.array([(r.gen, r.idx) for r in rows], dtype=np.int64).reshape(-1, 2)
    F = np.array([unpack(r.f) for r in rows], dtype=np.float64)
    G = np.array([unpack(r.g) for r in rows], dtype=np.float64)
    return keys, F, G


def load_offspring_genomes(
    session: Session, *, job_id: int, keys: list[tuple[int, int]]
) -> dict[tuple[int, int], np.ndarray]:
    """The genomes of offspring `keys` ((generation, index)); StorageError if retention pruned any."""
    gens = sorted({g for g, _ in keys})
    rows = session.execute(
        select(GenerationRow.gen, GenerationRow.offspring_x).where(
            GenerationRow.job_id == job_id, GenerationRow.gen.in_(gens)
        )
    ).all()
    offspring = {r.gen: unpack(r.offspring_x) for r in rows}
    out = {}
    for g, i in keys:
        X = offspring.get(g)
        if X is None:
            raise StorageError(f"job {job_id}: genomes of generation {g} still in flight were pruned")
        out[(g, i)] = X[i]
    return out
