"""NSGA-II's rank-and-crowding survival (pymoo 0.6.2), on pymoo's population read once and on arrays.

`Survival.do` splits the merged population (survivors + offspring, 2000 individuals at population
1000) by feasibility with `pop.get("F", "CV", "FEAS")`, which looks every key up by name on every
individual; that lookup was most of the coordinator's `tell`. `ArrayRankAndCrowding` reads the same
attributes of the same individuals once (the initial generation's tell, through pymoo), and
`survive` does the whole survival on `PopulationArrays` (every later one): the same split, pymoo's
own non-dominated sorting, crowding distance and randomized argsort, so the survivors, their order,
ranks, crowding and the generator's draws are pymoo's (`tests/service/test_runner_mating.py`
compares whole runs with pymoo's own survival).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pymoo.core.population import Population
from pymoo.operators.survival.rank_and_crowding import RankAndCrowding
from pymoo.util import default_random_state
from pymoo.util.randomized_argsort import randomized_argsort

from service.runner.duplicates import _Rows
from service.runner.tournament import _Columns


def split_by_feasibility(pop: Any) -> tuple[np.ndarray, np.ndarray]:
    """`pymoo.core.survival.split_by_feasibility(pop, sort_infeas_by_cv=True)`: the feasible indices,
    and the infeasible ones ordered by violation (the same `argsort`, so ties fall as in pymoo)."""
    inds = list(pop)
    CV = np.array([ind.CV for ind in inds])
    b = np.array([ind.FEAS for ind in inds])
    feasible = np.where(b)[0]
    infeasible = np.where(~b)[0]
    infeasible = infeasible[np.argsort(CV[infeasible, 0])]
    return feasible, infeasible


class ArrayRankAndCrowding(RankAndCrowding):  # type: ignore[misc]  # pymoo has no type hints
    """`RankAndCrowding` whose feasibility split reads each individual once (module docstring)."""

    @default_random_state  # type: ignore[untyped-decorator]
    def do(self, problem: Any, pop: Any, *args: Any, n_survive: int | None = None, random_state: Any = None,
           return_indices: bool = False, **kwargs: Any) -> Any:
        """`pymoo.core.survival.Survival.do`, statement for statement, with the split above."""
        if len(pop) == 0 or return_indices or not (self.filter_infeasible and problem.has_constraints()):
            return super().do(problem, pop, *args, n_survive=n_survive, random_state=random_state,
                              return_indices=return_indices, **kwargs)
        n_survive = len(pop) if n_survive is None else n_survive
        n_survive = min(n_survive, len(pop))
        feas, infeas = split_by_feasibility(pop)
        if len(feas) == 0:
            survivors = Population()
        else:
            survivors = self._do(problem, pop[feas], *args, n_survive=min(len(feas), n_survive),
                                 random_state=random_state, **kwargs)
        n_remaining = n_survive - len(survivors)
        if n_remaining > 0:
            survivors = Population.merge(survivors, pop[infeas[:n_remaining]])
        return survivors

    def _do(self, problem: Any, pop: Any, *args: Any, random_state: Any = None, n_survive: int | None = None,
            **kwargs: Any) -> Population:
        """`RankAndCrowding._do` with the objectives read as attributes (the same arrays)."""
        F = np.array([ind.F for ind in pop]).astype(float, copy=False)
        survivors: list[int] = []
        fronts = self.nds.do(F, n_stop_if_ranked=n_survive)
        for k, front in enumerate(fronts):
            kept = np.arange(len(front))
            if len(survivors) + len(kept) > n_survive:
                n_remove = len(survivors) + len(front) - n_survive
                crowding_of_front = self.crowding_func.do(F[front, :], n_remove=n_remove)
                kept = randomized_argsort(crowding_of_front, order="descending", method="numpy",
                                          random_state=random_state)
                kept = kept[:-n_remove]
            else:
                crowding_of_front = self.crowding_func.do(F[front, :], n_remove=0)
            for j, i in enumerate(front):
                ind = pop[i]
                ind.set("rank", k)
                ind.set("crowding", crowding_of_front[j])
            survivors.extend(front[kept])
        return pop[survivors]


@dataclass
class PopulationArrays:
    """A population as the columns NSGA-II reads and writes: genomes, objectives, constraints, their
    violation, rank and crowding (-1 / NaN: never ranked, an infeasible individual) and origin."""

    X: np.ndarray
    F: np.ndarray
    G: np.ndarray
    CV: np.ndarray  # (n, 1)
    rank: np.ndarray  # int64
    crowding: np.ndarray  # float64
    origin: np.ndarray  # (n, 2) int64
    _rows: _Rows | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.X)

    @classmethod
    def evaluated(cls, X: np.ndarray, F: np.ndarray, G: np.ndarray, origin: np.ndarray) -> PopulationArrays:
        """New individuals with their objectives and constraints, as pymoo's evaluator leaves them."""
        n = len(X)
        return cls(np.asarray(X, dtype=np.float64), np.asarray(F, dtype=np.float64).reshape(n, -1),
                   np.asarray(G, dtype=np.float64).reshape(n, -1), violation(np.asarray(G, dtype=np.float64)
                                                                     .reshape(n, -1)),
                   np.full(n, -1, dtype=np.int64), np.full(n, np.nan), np.asarray(origin, dtype=np.int64).reshape(n, 2))

    def take(self, index: np.ndarray) -> PopulationArrays:
        return PopulationArrays(self.X[index], self.F[index], self.G[index], self.CV[index], self.rank[index],
                                self.crowding[index], self.origin[index])

    def concat(self, other: PopulationArrays) -> PopulationArrays:
        """`Population.merge(self, other)`: self's individuals first."""
        return PopulationArrays(*(np.concatenate([a, b]) for a, b in (
            (self.X, other.X), (self.F, other.F), (self.G, other.G), (self.CV, other.CV), (self.rank, other.rank),
            (self.crowding, other.crowding), (self.origin, other.origin))))

    def columns(self) -> _Columns:
        """What the binary tournaments read (rank and crowding NaN where pymoo has None)."""
        rank = np.where(self.rank < 0, np.nan, self.rank.astype(float))
        return _Columns(self.CV[:, 0].copy(), self.F, rank, self.crowding)

    def rows(self) -> _Rows:
        """The genomes as the duplicate test reads them, derived once."""
        if self._rows is None:
            self._rows = _Rows.of(self.X)
        return self._rows


def violation(G: np.ndarray) -> np.ndarray:
    """pymoo's constraint violation of each row of `G` (`Individual.CV` with the default config: the
    sum of the positive parts of the inequality constraints, plus 0.0 for the absent equalities),
    computed for all rows at once; (n, 1)."""
    if G.shape[1] == 0:
        return np.zeros((len(G), 1))
    return (np.sum(np.maximum(0.0, G - 0.0), axis=1) + 0.0).reshape(-1, 1)


def survive(survival: RankAndCrowding, pop: PopulationArrays, n_survive: int, constrained: bool,
            random_state: np.random.Generator) -> PopulationArrays:
    """`Survival.do` with `RankAndCrowding._do` (NSGA-II's default, crowding distance) on arrays: the
    survivors in pymoo's order, rank and crowding set as pymoo sets them, the same random draws."""
    n_survive = min(n_survive, len(pop))
    rank, crowding = pop.rank.copy(), pop.crowding.copy()

    def ranked(index: np.ndarray, n: int) -> np.ndarray:
        F = pop.F[index].astype(float, copy=False)
        survivors: list[int] = []
        for k, front in enumerate(survival.nds.do(F, n_stop_if_ranked=n)):
            kept = np.arange(len(front))
            if len(survivors) + len(kept) > n:
                n_remove = len(survivors) + len(front) - n
                crowding_of_front = survival.crowding_func.do(F[front, :], n_remove=n_remove)
                kept = randomized_argsort(crowding_of_front, order="descending", method="numpy",
                                          random_state=random_state)[:-n_remove]
            else:
                crowding_of_front = survival.crowding_func.do(F[front, :], n_remove=0)
            rank[index[front]] = k
            crowding[index[front]] = crowding_of_front
            survivors.extend(front[kept])
        return index[np.asarray(survivors, dtype=np.int64)]

    if constrained:
        feasible = np.where(pop.CV[:, 0] <= 0.0)[0]  # `Individual.FEAS` with cv_eps 0
        infeasible = np.where(~(pop.CV[:, 0] <= 0.0))[0]
        infeasible = infeasible[np.argsort(pop.CV[infeasible, 0])]
        chosen = ranked(feasible, min(len(feasible), n_survive)) if len(feasible) else np.empty(0, dtype=np.int64)
        n_remaining = n_survive - len(chosen)
        if n_remaining > 0:
            chosen = np.concatenate([chosen, infeasible[:n_remaining]])
    else:
        chosen = ranked(np.arange(len(pop)), n_survive)
    out = PopulationArrays(pop.X, pop.F, pop.G, pop.CV, rank, crowding, pop.origin).take(chosen)
    return out
