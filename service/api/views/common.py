"""What every view shares: the retention note, the pruned-genomes error, JSON-safe floats."""

from __future__ import annotations

import math

import numpy as np

from service.storage.reads import JobView


class GenomesPruned(LookupError):
    """Genomes asked for were removed by the retention policy (objectives remain)."""


def retention_note(job: JobView, gen: int) -> str:
    k = job.job_spec.keep_every_k
    return (
        f"genomes of job {job.id} generation {gen} were pruned by the retention policy (keep_every_k={k}): "
        f"genomes of whole populations are kept for generation 1, every generation divisible by {k} and the latest "
        "committed generation; the genomes of every generation's first front (GET .../pareto?generation=N) and of "
        "the Pareto archive are always kept, as are objectives and constraints of every generation"
    )


def finite_or_none(a: np.ndarray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(a, dtype=np.float64).reshape(-1)]


def as_rows(a: np.ndarray | None, n: int) -> list[list[float]]:
    """`a` as n rows; n may be 0 (an empty first front is a normal answer, not an error)."""
    if a is None or n == 0:
        return []
    return np.asarray(a, dtype=np.float64).reshape(n, -1).tolist()
