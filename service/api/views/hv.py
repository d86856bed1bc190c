"""Hypervolume of committed generations for the views (reference point and values cached)."""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session

from service.api import hypervolume as hvmod
from service.storage import reads
from service.storage.reads import JobView


def hv_reference(session: Session, job: JobView, cache_ns: str) -> hvmod.HVReference | None:
    ref = hvmod.static_reference(job.problem, job.description)
    if ref is not None:
        return ref
    key = ("ref", cache_ns, job.id, job.created_at)
    found = hvmod.HV_CACHE.get_or_compute(key, lambda: reads.first_feasible_objectives(session, job_id=job.id))
    if found is None:  # nothing feasible yet: do not keep the miss, a later generation may fix it
        hvmod.HV_CACHE.discard(key)
        return None
    _, F, CV = found
    return hvmod.reference_from_population(F, CV)


def generation_hv(
    session: Session, job: JobView, gen: int, cache_ns: str, F: np.ndarray | None = None, CV: np.ndarray | None = None
) -> float | None:
    """HV of committed generation `gen` (cached; F/CV may be passed when already loaded)."""
    ref = hv_reference(session, job, cache_ns)
    if ref is None:
        return None

    def compute() -> float | None:
        nonlocal F, CV
        if F is None or CV is None:
            got = reads.generation_objectives(session, job_id=job.id, gen=gen)
            if got is None:
                return None
            F, CV = got
        return hvmod.hypervolume(F, CV, ref)

    return hvmod.HV_CACHE.get_or_compute(("hv", cache_ns, job.id, job.created_at, gen), compute)
