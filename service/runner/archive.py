"""The bounded Pareto archive: feasible non-dominated individuals seen so far, capped by crowding.

Not part of the algorithm's state (NSGA-II never reads it), so it cannot affect reproducibility; it
exists so the genomes of the best trade-offs survive retention pruning of old generations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pymoo.operators.survival.rank_and_crowding.metrics import calc_crowding_distance
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

from service.storage.generations import ArchiveUpdate


@dataclass
class Archive:
    keys: np.ndarray  # (m, 2) int64 (generation, index)
    F: np.ndarray  # (m, n_obj)
    G: np.ndarray  # (m, n_constr)

    @classmethod
    def empty(cls, n_obj: int, n_constr: int) -> Archive:
        return cls(np.empty((0, 2), np.int64), np.empty((0, n_obj)), np.empty((0, n_constr)))

    def update(
        self,
        *,
        gen: int,
        X: np.ndarray,
        F: np.ndarray,
        G: np.ndarray,
        cap: int,
        failed: np.ndarray | None = None,
        new_keys: np.ndarray | None = None,
    ) -> ArchiveUpdate:
        """Merge generation `gen`'s evaluated offspring (failed ones never enter); mutate self and
        return the row changes. `new_keys` (n, 2): their (generation, index) when they are not simply
        generation `gen`'s offspring in order (steady-state steps apply results of any generation)."""
        n_new = len(F)
        if new_keys is None:
            new_keys = np.column_stack([np.full(n_new, gen), np.arange(n_new)])
        keys = np.vstack([self.keys, np.asarray(new_keys).reshape(n_new, 2)]).astype(np.int64)
        allF = np.vstack([self.F.reshape(len(self.keys), F.shape[1]), F])
        allG = np.vstack([self.G.reshape(len(self.keys), G.shape[1]), G])
        feasible = np.all(allG <= 0.0, axis=1) & np.all(np.isfinite(allF), axis=1)
        if failed is not None:
            feasible[len(self.keys) :] &= ~np.asarray(failed, dtype=bool)
        cand = np.flatnonzero(feasible)
        if len(cand):
            front = cand[NonDominatedSorting().do(allF[cand], only_non_dominated_front=True)]
            front = np.sort(front)
            if len(front) > cap:
                cd = calc_crowding_distance(allF[front])
                order = np.lexsort((front, -cd))  # most isolated first; ties broken by key order
                front = np.sort(front[order[:cap]])
        else:
            front = np.empty(0, dtype=np.int64)
        keep = np.zeros(len(keys), dtype=bool)
        keep[front] = True
        n_old = len(self.keys)
        remove = [tuple(map(int, k)) for k in self.keys[~keep[:n_old]]]
        added = np.flatnonzero(keep[n_old:])
        self.keys, self.F, self.G = keys[keep], allF[keep], allG[keep]
        return ArchiveUpdate(
            remove=remove,
            add_keys=[tuple(map(int, keys[n_old + j])) for j in added],
            add_x=X[added],
            add_f=F[added],
            add_g=G[added],
        )
