"""Hypervolume per committed generation, with a documented reference point per problem.

HV is computed with pymoo's `HV` indicator over the *feasible* members of a generation (CV <= 0), after
normalising each objective to the box between an ideal point z and a reference point r:
f' = (f - z) / (r - z), reference point (1, ..., 1). So the value is the fraction of the box [z, r]
that the population dominates: 0 when no feasible member beats r in every objective, ~0.97 for the
true ZDT1 front. It can exceed 1 only if some member beats the ideal point (which is a scale, not a
bound, for fixed-speed's speed). Reference points:

- zdt1, zdt2: z = (0, 0), r = (1.1, 11): f1 = x1 is in [0, 1] and f2 <= g <= 10; r is the upper
  bound plus 10 % of the range, so every member that is not the worst possible counts.
- zdt3: z = (0, -1), r = (1.1, 11) (its f2 dips to about -0.77).
- fixed-speed: torque z = 0, r = 12 * F_max**2 (every joint at the motor's force limit for the whole
  trial: the objective's upper bound; F_max from the job's frozen simulation settings); speed (minus
  the mean forward speed) z = -(upper bound of the genome's target speed), r = 0: a gait that does
  not move forward adds nothing.
- any other problem (cpg-gru): z = min and r = max + 10 % of the range (+1 where the range is 0) of
  the feasible objectives of the job's first generation that has a feasible member. Committed
  generations are immutable, so this point never changes once chosen.

A committed generation never changes, so its value is cached in process (LRU, keyed by the database
URL, the job's id and creation time, and the generation).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymoo.indicators.hv import HV

from service.jobs.description import ProblemDescription

ZDT_RULE = "bounds: ideal = objective lower bounds, reference = upper bounds + 10 % of the range"
FIXED_SPEED_RULE = (
    "torque: ideal 0, reference 12 * force_limit^2 (every joint saturated all trial); "
    "speed: ideal -(max target speed of the genome), reference 0 (no forward progress)"
)
FIRST_GEN_RULE = (
    "first generation with a feasible member: ideal = min, reference = max + 10 % of the range (+1 if zero)"
)
N_JOINTS = 12


@dataclass(frozen=True)
class HVReference:
    ideal: np.ndarray
    reference: np.ndarray
    rule: str


def rule_for(problem: str) -> str:
    if problem.startswith("zdt"):
        return ZDT_RULE
    if problem == "fixed-speed":
        return FIXED_SPEED_RULE
    return FIRST_GEN_RULE


def static_reference(problem: str, description: ProblemDescription) -> HVReference | None:
    """The reference of a problem that has one from its bounds; None for the first-generation rule."""
    if problem in ("zdt1", "zdt2"):
        return HVReference(np.array([0.0, 0.0]), np.array([1.1, 11.0]), ZDT_RULE)
    if problem == "zdt3":
        return HVReference(np.array([0.0, -1.0]), np.array([1.1, 11.0]), ZDT_RULE)
    if problem == "fixed-speed":
        sim = description.config.get("sim") or {}
        force_limit = float(sim.get("force_limit", 3.0))
        names = description.var_names
        v_max = float(description.xu[names.index("speed")]) if "speed" in names else 2.0
        return HVReference(np.array([0.0, -v_max]), np.array([N_JOINTS * force_limit**2, 0.0]), FIXED_SPEED_RULE)
    return None


def reference_from_population(F: np.ndarray, CV: np.ndarray) -> HVReference | None:
    """The first-generation rule applied to one population (None if it has no feasible member)."""
    feasible = F[np.asarray(CV).reshape(-1) <= 0.0]
    if len(feasible) == 0:
        return None
    lo, hi = feasible.min(axis=0), feasible.max(axis=0)
    span = hi - lo
    return HVReference(lo, hi + np.where(span > 0, 0.1 * span, 1.0), FIRST_GEN_RULE)


def hypervolume(F: np.ndarray, CV: np.ndarray, ref: HVReference) -> float:
    """Normalised hypervolume of the feasible rows of F (0.0 when none is feasible or none beats r)."""
    F = np.asarray(F, dtype=np.float64).reshape(len(CV), -1)
    feasible = F[(np.asarray(CV).reshape(-1) <= 0.0) & np.all(np.isfinite(F), axis=1)]
    if len(feasible) == 0:
        return 0.0
    scaled = (feasible - ref.ideal) / (ref.reference - ref.ideal)
    scaled = scaled[np.all(scaled < 1.0, axis=1)]
    if len(scaled) == 0:
        return 0.0
    return float(HV(ref_point=np.ones(scaled.shape[1]))(scaled))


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
