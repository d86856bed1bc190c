"""Hypervolume of committed generations for the API: the definitions (reference point per problem,
normalised HV) live in `service.jobs.convergence`, shared with the commit that stores each
generation's point; this module re-exports them, reads a job's reference and a generation's value
where no stored point answers, and keeps the process caches.

A committed generation never changes, so its value is cached in process (LRU, keyed by the database
URL, the job's id and creation time, and the generation).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.jobs.convergence import (
    FIRST_GEN_RULE,
    FIXED_SPEED_RULE,
    N_JOINTS,
    ZDT_RULE,
    HVReference,
    hypervolume,
    reference_from_population,
    rule_for,
    static_reference,
)
from service.storage import reads
from service.storage.reads import JobView

__all__ = [
    "FIRST_GEN_RULE", "FIXED_SPEED_RULE", "HV_CACHE", "N_JOINTS", "ZDT_RULE", "HVReference", "LRUCache",
    "generation_hv", "hv_reference", "hypervolume", "reference_from_population", "rule_for", "static_reference",
]


class LRUCache:
    """A small thread-safe LRU map (API requests run on a thread pool)."""

    def __init__(self, maxsize: int = 100_000) -> None:
        self.maxsize = maxsize
        self._data: OrderedDict[Hashable, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get_or_compute(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
        value = compute()  # outside the lock: two racers compute the same immutable value
        with self._lock:
            self._data[key] = value
            self._data.move_to_end(key)
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)
        return value

    def get(self, key: Hashable) -> Any:
        """The kept value, or None (and no entry is made)."""
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
        return None

    def put(self, key: Hashable, value: Any) -> None:
        self.get_or_compute(key, lambda: value)

    def discard(self, key: Hashable) -> None:
        with self._lock:
            self._data.pop(key, None)

    def __len__(self) -> int:
        return len(self._data)


HV_CACHE = LRUCache()


def hv_reference(session: Session, job: JobView, cache_ns: str) -> HVReference | None:
    """The job's reference as the history reports it, read once per process (it never changes once found)."""
    ref = static_reference(job.problem, job.description)
    if ref is not None:
        return ref
    key = ("ref", cache_ns, job.id, job.created_at)
    found = HV_CACHE.get_or_compute(key, lambda: reads.first_feasible_objectives(session, job_id=job.id))
    if found is None:  # nothing feasible yet: do not keep the miss, a later generation may fix it
        HV_CACHE.discard(key)
        return None
    _, F, CV = found
    return reference_from_population(F, CV)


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
        return hypervolume(F, CV, ref)

    return HV_CACHE.get_or_compute(("hv", cache_ns, job.id, job.created_at, gen), compute)
