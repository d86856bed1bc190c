"""Hypervolume of committed generations for the API: the definitions (reference point per problem,
normalised HV) live in `service.jobs.convergence`, shared with the commit that stores each
generation's point; this module re-exports them and keeps the process caches.

A committed generation never changes, so its value is cached in process (LRU, keyed by the database
URL, the job's id and creation time, and the generation).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from typing import Any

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

__all__ = [
    "FIRST_GEN_RULE", "FIXED_SPEED_RULE", "HV_CACHE", "N_JOINTS", "ZDT_RULE", "HVReference", "LRUCache", "hypervolume",
    "reference_from_population", "rule_for", "static_reference",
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
