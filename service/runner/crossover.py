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
from pymoo.operators.repair.bounds_repair import repair_clamp
from pymoo.util import default_random_state


def cross_sbx_kept(
    X: np.ndarray, xl: np.ndarray, xu: np.ndarray, eta: np.ndarray, prob_var: np.ndarray, prob_bin: np.ndarray,
    kept: np.ndarray, random_state: np.random.Generator, eps: float = 1.0e-14,
) -> np.ndarray:
    """`pymoo.operators.crossover.sbx.cross_sbx` for the matings `kept` (the other matings come back as
    their parents); the same draws from `random_state`."""
    _, n_matings, n_var = X.shape
    cross = random_state.random((n_matings, n_var)) < prob_var
    cross[np.abs(X[0] - X[1]) <= eps] = False
    cross[:, xl == xu] = False
    n_cross = int(cross.sum())
    rand_all = random_state.random(n_cross)  # pymoo draws one per crossed gene of every mating
    sel = np.zeros((n_matings, n_var), dtype=bool)
    sel[kept] = cross[kept]  # the crossed genes whose children are kept
    pick = sel[cross]  # ... among all crossed genes, in pymoo's (row-major) order
    rows, cols = np.nonzero(sel)  # the same elements, in the same order, as indexing with `sel`
    p1, p2 = X[0][rows, cols], X[1][rows, cols]
    sm = p1 < p2
    y1, y2 = np.where(sm, p1, p2), np.where(sm, p2, p1)
    _xl, _xu = xl[cols], xu[cols]  # pymoo: the bounds repeated per mating, then masked
    eta_s = eta[rows, 0]
    prob_bin_all = prob_bin[np.nonzero(cross)[0], 0]
    rand = rand_all[pick]

    def calc_betaq(beta: np.ndarray) -> np.ndarray:
        alpha = 2.0 - np.power(beta, -(eta_s + 1.0))
        mask, mask_not = (rand <= (1.0 / alpha)), (rand > (1.0 / alpha))
        betaq = np.zeros(mask.shape)
        betaq[mask] = np.power((rand * alpha), (1.0 / (eta_s + 1.0)))[mask]
        betaq[mask_not] = np.power((1.0 / (2.0 - rand * alpha)), (1.0 / (eta_s + 1.0)))[mask_not]
        return betaq

    delta = y2 - y1
    beta = 1.0 + (2.0 * (y1 - _xl) / delta)
    c1 = 0.5 * ((y1 + y2) - calc_betaq(beta) * delta)
    beta = 1.0 + (2.0 * (_xu - y2) / delta)
    c2 = 0.5 * ((y1 + y2) + calc_betaq(beta) * delta)
    child1, child2 = np.where(sm, c1, c2), np.where(sm, c2, c1)
    swap_all = random_state.random(len(prob_bin_all)) < prob_bin_all  # drawn for every crossed gene
    b = np.bitwise_xor(swap_all[pick], p1 > p2)
    child1, child2 = np.where(b, (child2, child1), (child1, child2))
    Q = np.copy(X)
    Q[0, rows, cols] = child1
    Q[1, rows, cols] = child2
    for q in Q:  # the clamp is elementwise: only the kept matings' rows are ever read
        q[kept] = repair_clamp(q[kept], xl, xu)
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

    def cross(self, problem: Any, X: np.ndarray, *args: Any, random_state: Any, **kwargs: Any) -> np.ndarray:
        """The rest of `Crossover.do` on the parents' genomes `X` (parent, mating, gene): the offspring
        genomes, in `Population.new`'s row order (all first children, then all second children)."""
        n_parents, n_offsprings = self.n_parents, self.n_offsprings
        n_matings = X.shape[1]
        if self.vtype is not None:
            X = X.astype(self.vtype)
        Xp = np.empty(shape=(n_offsprings, n_matings, problem.n_var), dtype=X.dtype)
        prob = get(self.prob, size=n_matings)
        cross = random_state.random(n_matings) < prob
        if np.any(cross):
            Q = self._do(problem, X, *args, random_state=random_state, kept=cross, **kwargs)
            Xp[:, cross] = Q[:, cross]
        for k in np.flatnonzero(~cross):
            if n_offsprings < n_parents:
                s: Any = random_state.choice(np.arange(self.n_parents), size=n_offsprings, replace=False)
            elif n_offsprings == n_parents:
                s = np.arange(n_parents)
            else:
                s = []
                while len(s) < n_offsprings:
                    s.extend(random_state.permutation(n_parents))
                s = s[:n_offsprings]
            Xp[:, k] = np.copy(X[s, k])
        return Xp.reshape(-1, X.shape[-1])

    def _do(self, problem: Any, X: np.ndarray, *args: Any, random_state: Any = None, kept: Any = None,
            **kwargs: Any) -> np.ndarray:
        """`SimulatedBinaryCrossover._do` with `cross_sbx_kept` (all matings kept when none given)."""
        _, n_matings, _ = X.shape
        eta, prob_var, prob_exch, prob_bin = get(self.eta, self.prob_var, self.prob_exch, self.prob_bin,
                                                 size=(n_matings, 1))
        rand = random_state.random((len(prob_bin), 1))
        prob_bin[rand > prob_exch] = 0.0
        kept = np.ones(n_matings, dtype=bool) if kept is None else np.asarray(kept, dtype=bool)
        Q = cross_sbx_kept(X.astype(float), problem.xl, problem.xu, eta, prob_var, prob_bin, kept, random_state)
        if self.n_offsprings == 1:
            rand = random_state.random(size=n_matings) < 0.5
            Q[0, rand] = Q[1, rand]
            Q = Q[[0]]
        return Q
