"""pymoo's SBX crossover, with the same offspring and the same random draws, computed only for the
matings that keep their children.

pymoo 0.6.2's `Crossover.do` draws which matings cross (probability `prob`, the thesis's 0.3), then
runs SBX on *every* mating and keeps the children of the crossing ones ("we can not prefilter for
cross first"). Its cost is elementwise in (matings x genes): for 2407-gene genomes at population
1000, with mating repeated until duplicate elimination has enough offspring (≈ 14 rounds), SBX was
the largest part of `ask` (`benchmarks/cluster_scale.py --genes 2407 --profile`). Here the random
numbers are drawn exactly as pymoo draws them (the same calls, the same sizes, in the same order, so
the generator ends in the same state), and the arithmetic of the children is pymoo's, elementwise,
on the genes of the crossing matings only: elementwise numpy operations give each element the same
value whatever else the array holds, so every kept child is pymoo's bit for bit
(`tests/service/test_runner_crossover.py` compares offspring and generator states over whole runs).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.core.population import Population
from pymoo.core.variable import get
from pymoo.operators.crossover.sbx import SBX
from pymoo.util import default_random_state


def cross_sbx_kept(
    X: np.ndarray, xl: np.ndarray, xu: np.ndarray, eta: np.ndarray, prob_var: np.ndarray, prob_bin: np.ndarray,
    kept: np.ndarray, random_state: np.random.Generator, eps: float = 1.0e-14, overwrite: bool = False,
) -> np.ndarray:
    """`pymoo.operators.crossover.sbx.cross_sbx` for the matings `kept`; the same draws from
    `random_state`. Only the kept matings' rows of the result are set (the caller reads no other);
    with `overwrite` they are written into `X` itself, which is returned: the other matings' rows
    are then their parents, which is what `Crossover.do` makes of them."""
    _, n_matings, n_var = X.shape
    cross = random_state.random((n_matings, n_var)) < prob_var
    same = np.subtract(X[0], X[1])
    np.abs(same, out=same)
    cross &= ~(same <= eps)  # as pymoo's `cross[abs(..) <= eps] = False`, NaN included
    del same
    fixed = xl == xu
    if fixed.any():
        cross[:, fixed] = False
    counts = cross.sum(axis=1)  # crossed genes per mating
    n_cross = int(counts.sum())
    rand_all = random_state.random(n_cross)  # pymoo draws one per crossed gene of every mating
    kept_rows = np.flatnonzero(kept)
    local, cols = np.nonzero(cross[kept_rows])  # the kept matings' crossed genes, row-major as pymoo's
    rows = kept_rows[local]
    k_counts = counts[kept_rows]
    # where each of them is among all crossed genes (pymoo's order): its mating's first, plus its rank
    at = (np.cumsum(counts) - counts)[rows] + np.arange(len(rows)) - np.repeat(np.cumsum(k_counts) - k_counts, k_counts)
    p1, p2 = X[0][rows, cols], X[1][rows, cols]
    sm = p1 < p2
    y1, y2 = np.where(sm, p1, p2), np.where(sm, p2, p1)
    _xl, _xu = xl[cols], xu[cols]  # pymoo: the bounds repeated per mating, then masked
    eta_s = eta[rows, 0]
    rand = rand_all[at]

    def calc_betaq(beta: np.ndarray) -> np.ndarray:
        # pymoo computes both branches for every gene and keeps one; each is computed here for the
        # genes that keep it (elementwise, the same numbers)
        alpha = 2.0 - np.power(beta, -(eta_s + 1.0))
        inv = 1.0 / alpha
        mask, mask_not = (rand <= inv), (rand > inv)
        betaq = np.zeros(mask.shape)
        r, a, e = rand[mask], alpha[mask], eta_s[mask]
        betaq[mask] = np.power((r * a), (1.0 / (e + 1.0)))
        r, a, e = rand[mask_not], alpha[mask_not], eta_s[mask_not]
        betaq[mask_not] = np.power((1.0 / (2.0 - r * a)), (1.0 / (e + 1.0)))
        return betaq

    delta = y2 - y1
    beta = 1.0 + (2.0 * (y1 - _xl) / delta)
    c1 = 0.5 * ((y1 + y2) - calc_betaq(beta) * delta)
    beta = 1.0 + (2.0 * (_xu - y2) / delta)
    c2 = 0.5 * ((y1 + y2) + calc_betaq(beta) * delta)
    child1, child2 = np.where(sm, c1, c2), np.where(sm, c2, c1)
    swap_all = random_state.random(n_cross)  # drawn for every crossed gene
    b = np.bitwise_xor(swap_all[at] < prob_bin[rows, 0], p1 > p2)
    child1, child2 = np.where(b, (child2, child1), (child1, child2))
    Qk = X[:, kept_rows]  # a copy (fancy indexing)
    Qk[0, local, cols] = child1
    Qk[1, local, cols] = child2
    np.copyto(Qk, xl, where=Qk < xl)  # `repair_clamp`: np.where(Q < xl, xl, Q), elementwise, in place
    np.copyto(Qk, xu, where=Qk > xu)
    Q = X if overwrite else np.empty_like(X)
    Q[:, kept_rows] = Qk
    return Q


class KeptSBX(SBX):  # type: ignore[misc]  # pymoo has no type hints
    """`SBX` whose children are computed only for the matings that keep them (module docstring)."""

    @default_random_state  # type: ignore[untyped-decorator]
    def do(self, problem: Any, pop: Any, parents: Any = None, *args: Any, random_state: Any = None,
           **kwargs: Any) -> Population:
        """`pymoo.core.crossover.Crossover.do`, statement for statement, handing `cross` to `_do`."""
        if parents is not None:
            pop = [pop[mating] for mating in parents]
        X = np.swapaxes(np.array([[parent.get("X") for parent in mating] for mating in pop]), 0, 1)
        return Population.new("X", self.cross(problem, X, *args, random_state=random_state, **kwargs))

    def cross(self, problem: Any, X: np.ndarray, *args: Any, random_state: Any, overwrite: bool = False,
              **kwargs: Any) -> np.ndarray:
        """The rest of `Crossover.do` on the parents' genomes `X` (parent, mating, gene): the offspring
        genomes, in `Population.new`'s row order (all first children, then all second children).
        `overwrite`: `X` is the caller's to spend; the children are then made in it."""
        n_parents, n_offsprings = self.n_parents, self.n_offsprings
        n_matings = X.shape[1]
        if self.vtype is not None:
            X = X.astype(self.vtype)
        prob = get(self.prob, size=n_matings)
        cross = random_state.random(n_matings) < prob
        if n_offsprings == n_parents and overwrite and X.dtype == np.float64 and X.flags.c_contiguous:
            # a mating that does not cross has its parents as children (no draws): the crossing ones'
            # children are written over their parents, in the caller's array
            if np.any(cross):
                self._do(problem, X, *args, random_state=random_state, kept=cross, overwrite=True, **kwargs)
            return X.reshape(-1, X.shape[-1])
        Xp = np.empty(shape=(n_offsprings, n_matings, problem.n_var), dtype=X.dtype)
        if np.any(cross):
            Q = self._do(problem, X, *args, random_state=random_state, kept=cross, **kwargs)
            Xp[:, cross] = Q[:, cross]
        if n_offsprings == n_parents:  # a mating that does not cross has its parents as children: no draws
            Xp[:, ~cross] = X[:, ~cross]
        else:
            for k in np.flatnonzero(~cross):
                if n_offsprings < n_parents:
                    s: Any = random_state.choice(np.arange(self.n_parents), size=n_offsprings, replace=False)
                else:
                    s = []
                    while len(s) < n_offsprings:
                        s.extend(random_state.permutation(n_parents))
                    s = s[:n_offsprings]
                Xp[:, k] = np.copy(X[s, k])
        return Xp.reshape(-1, X.shape[-1])

    def _do(self, problem: Any, X: np.ndarray, *args: Any, random_state: Any = None, kept: Any = None,
            overwrite: bool = False, **kwargs: Any) -> np.ndarray:
        """`SimulatedBinaryCrossover._do` with `cross_sbx_kept` (all matings kept when none given)."""
        _, n_matings, _ = X.shape
        eta, prob_var, prob_exch, prob_bin = get(self.eta, self.prob_var, self.prob_exch, self.prob_bin,
                                                 size=(n_matings, 1))
        rand = random_state.random((len(prob_bin), 1))
        prob_bin[rand > prob_exch] = 0.0
        kept = np.ones(n_matings, dtype=bool) if kept is None else np.asarray(kept, dtype=bool)
        Q = cross_sbx_kept(X.astype(float, copy=False), problem.xl, problem.xu, eta, prob_var, prob_bin, kept,
                           random_state, overwrite=overwrite and self.n_offsprings == 2)
        if self.n_offsprings == 1:
            rand = random_state.random(size=n_matings) < 0.5
            Q[0, rand] = Q[1, rand]
            Q = Q[[0]]
        return Q
