"""NSGA-II's rank-and-crowding survival (pymoo 0.6.2) on a population held as arrays.

`Survival.do` splits the merged population (survivors + offspring, 2000 individuals at population
1000) by feasibility with `pop.get("F", "CV", "FEAS")`, which looks every key up by name on every
individual; that lookup was most of the coordinator's `tell`. `survive` does the whole survival on
`PopulationArrays`: the same split, pymoo's own non-dominated sorting, crowding distance and
randomized argsort, so the survivors, their order, ranks, crowding and the generator's draws are
pymoo's (`tests/service/test_runner_mating.py` compares whole runs with pymoo's own survival). The
initial generation, told once per job through pymoo's objects, keeps pymoo's `RankAndCrowding`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pymoo.operators.survival.rank_and_crowding import RankAndCrowding
from pymoo.util.randomized_argsort import randomized_argsort

from service.jobs.state import AlgorithmState
from service.runner.duplicates import _Rows
from service.runner.tournament import _Columns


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
        """New individuals (arrays of n rows) with their objectives and constraints, as pymoo's
        evaluator leaves them: never ranked."""
        n = len(X)
        return cls(X, F, G, violation(G), np.full(n, -1, dtype=np.int64), np.full(n, np.nan), origin)

    @classmethod
    def of_state(cls, state: AlgorithmState, n_obj: int, n_constr: int) -> PopulationArrays:
        """The survivors a captured state holds."""
        n = len(state.X)
        return cls(state.X.astype(np.float64), state.F.astype(np.float64).reshape(n, n_obj),
                   state.G.astype(np.float64).reshape(n, n_constr), state.CV.astype(np.float64).reshape(n, 1),
                   state.rank.astype(np.int64), state.crowding.astype(np.float64),
                   state.origin.astype(np.int64).reshape(n, 2))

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
    return PopulationArrays(pop.X, pop.F, pop.G, pop.CV, rank, crowding, pop.origin).take(chosen)
