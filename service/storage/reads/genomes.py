"""Reads of genomes, which retention keeps only in some places (docs/storage.md, retention): rows of
a generation's genome blob read by byte range, first-front genomes, and the search for one
evaluation's genome wherever it is still kept."""

from __future__ import annotations

from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from service.storage.arrays import MAX_HEADER, parse_header, unpack, unpack_kept
from service.storage.models import ArchiveRow, FrontGenomeRow, GenerationRow, stored
from service.storage.reads.populations import COMMITTED


def _blob_rows(session: Session, column: Any, where: tuple[Any, ...], start: int,
               stop: int) -> tuple[np.ndarray, int] | None:
    """(rows start..stop-1 of a 2-D blob column, number of rows), reading only those rows' bytes (a
    population of 1000 × 2407 genes is 19 MB; one genome is 19 kB). None where the blob is pruned."""
    head = session.execute(select(func.substr(column, 1, MAX_HEADER)).where(*where)).scalar_one_or_none()
    if head is None:
        return None
    dtype, shape, offset = parse_header(bytes(head))
    if len(shape) != 2:  # not the (n, n_var) layout every writer uses: read it whole
        whole = unpack(session.execute(select(column).where(*where)).scalar_one())
        assert whole is not None
        whole = whole.reshape(len(whole), -1)
        return whole[start:stop], len(whole)
    n, width = shape[0], shape[1] * dtype.itemsize
    start, stop = min(start, n), min(stop, n)
    if stop <= start:
        return np.empty((0, shape[1])), n
    data = session.execute(select(func.substr(column, offset + start * width + 1, (stop - start) * width))
                           .where(*where)).scalar_one()
    rows = np.frombuffer(bytes(data), dtype=dtype).astype(dtype.newbyteorder("="), copy=True)
    return rows.reshape(stop - start, shape[1]), n


def genome_rows(session: Session, *, job_id: int, gen: int, start: int, stop: int) -> tuple[np.ndarray, int] | None:
    """(rows start..stop-1 of generation `gen`'s population genomes, number of rows); None where
    retention pruned them (or the generation is not committed)."""
    where = (GenerationRow.job_id == job_id, GenerationRow.gen == gen, COMMITTED)
    return _blob_rows(session, GenerationRow.pop_x, where, start, stop)


def _blob_row(session: Session, column: Any, job_id: int, gen: int, index: int) -> np.ndarray | None:
    got = _blob_rows(session, column, (GenerationRow.job_id == job_id, GenerationRow.gen == gen), index, index + 1)
    return None if got is None or len(got[0]) == 0 else got[0][0]


def find_genome(session: Session, *, job_id: int, gen: int, index: int) -> np.ndarray | None:
    """The genome of evaluation (gen, index) wherever retention kept it: its generation's offspring,
    the archive, the first-front genomes, a kept population that holds it; None otherwise."""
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
        .where(GenerationRow.job_id == job_id, GenerationRow.gen >= gen, stored(GenerationRow.pop_x))
        .order_by(GenerationRow.gen)
    ):
        origin = unpack_kept(row.pop_origin)
        hit = np.flatnonzero((origin[:, 0] == gen) & (origin[:, 1] == index))
        if len(hit):
            return _blob_row(session, GenerationRow.pop_x, job_id, row.gen, int(hit[0]))
    return None


def _front_keys(session: Session, job_id: int, keys: np.ndarray, *cols: Any) -> list[Any]:
    """The rows of `cols` of the kept first-front genomes among `keys` ((generation, index) rows),
    one query per generation of origin (a population's members come from a handful of them)."""
    keys = np.asarray(keys, dtype=np.int64).reshape(-1, 2)
    out: list[Any] = []
    for gen in np.unique(keys[:, 0]):
        idx = [int(i) for i in keys[keys[:, 0] == gen, 1]]
        out.extend(session.execute(select(*cols).where(
            FrontGenomeRow.job_id == job_id, FrontGenomeRow.gen == int(gen), FrontGenomeRow.idx.in_(idx))).all())
    return out


def front_genomes(session: Session, *, job_id: int, keys: np.ndarray) -> dict[tuple[int, int], np.ndarray]:
    """Kept first-front genomes of the evaluations `keys` ((generation, index) rows), where stored."""
    rows = _front_keys(session, job_id, keys, FrontGenomeRow.gen, FrontGenomeRow.idx, FrontGenomeRow.x)
    return {(int(r.gen), int(r.idx)): unpack_kept(r.x) for r in rows}


def front_genomes_stored(session: Session, *, job_id: int, keys: np.ndarray) -> int:
    """How many of the evaluations `keys` have a kept first-front genome (their keys are read, not
    their genomes: a front of a thesis-sized job holds megabytes of genomes)."""
    return len(_front_keys(session, job_id, keys, FrontGenomeRow.gen, FrontGenomeRow.idx))
