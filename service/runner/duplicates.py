"""pymoo's duplicate elimination, with the same answers at a fraction of the cost for big genomes.

NSGA-II (pymoo 0.6.2) drops offspring within Euclidean distance `epsilon` (1e-16) of another
offspring or of a population member, and repeats mating until it has enough. With the thesis's
low crossover/mutation probabilities many offspring are copies of a parent, so at population 1000
mating runs ≈ 14 rounds per generation, each computing full distance matrices: for 2407-gene
genomes that is ≈ 10 s of coordinator time per generation (`benchmarks/cluster_scale.py`).

Same decision, fewer distances: if ‖a − b‖ ≤ ε then |Σa − Σb| ≤ √n·ε, and the computed row sums
are within n·u·Σ|x| of the exact ones (u: unit roundoff). So only pairs whose row sums are within
that window (found by sorting) can be duplicates, and exactly those pairs get the distance pymoo
computes (`scipy cdist`, pair by pair) and the same `<= epsilon` test. A row is flagged exactly when
pymoo's full matrix would flag it (tests compare both on exact, near and far duplicates, and whole
runs bit for bit).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.core.duplicate import DefaultDuplicateElimination
from pymoo.util.misc import cdist

_U = np.finfo(np.float64).eps / 2  # unit roundoff


class SortedDuplicateElimination(DefaultDuplicateElimination):
    """`DefaultDuplicateElimination` that computes distances only for possible duplicates."""

    def _do(self, pop: Any, other: Any, is_duplicate: np.ndarray) -> np.ndarray:
        X = np.asarray(self.func(pop), dtype=np.float64)
        Y = X if other is None else np.asarray(self.func(other), dtype=np.float64)
        if X.ndim != 2 or Y.ndim != 2 or not (np.isfinite(X).all() and np.isfinite(Y).all()):
            return super()._do(pop, other, is_duplicate)  # NaN/inf rows: leave them to pymoo's own rule
        n = X.shape[1]
        sx, sy = X.sum(axis=1), Y.sum(axis=1)
        scale = max(float(np.abs(X).sum(axis=1).max(initial=0.0)), float(np.abs(Y).sum(axis=1).max(initial=0.0)))
        window = np.sqrt(n) * self.epsilon * 1.01 + 8.0 * n * _U * scale + 1e-300
        order = np.argsort(sy, kind="stable")
        sorted_sy = sy[order]
        lo = np.searchsorted(sorted_sy, sx - window, side="left")
        hi = np.searchsorted(sorted_sy, sx + window, side="right")
        for i in np.flatnonzero(hi - lo > (1 if other is None else 0)):
            cand = order[lo[i] : hi[i]]
            if other is None:
                cand = cand[cand < i]  # pymoo compares a row with the rows before it only
            if len(cand):
                d = cdist(X[i : i + 1], Y[cand])
                d[np.isnan(d)] = np.inf
                if np.any(d <= self.epsilon):
                    is_duplicate[i] = True
        return is_duplicate
