"""NSGA-II's rank-and-crowding survival (pymoo 0.6.2) with the population read once, attribute by
attribute, instead of through `Population.get`'s generic per-key lookup.

`Survival.do` first splits the merged population (survivors + offspring, 2000 individuals at
population 1000) by feasibility with `pop.get("F", "CV", "FEAS")`, which looks every key up by name
on every individual; that lookup was most of the coordinator's `tell`. The values read here are the
same attributes of the same individuals (`Individual.F`, and `CV`/`FEAS`, which pymoo's `get` reaches
through the same properties), so the split, the survivors and their order are pymoo's;
`tests/service/test_runner_mating.py` compares whole runs with pymoo's own survival.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.core.population import Population
from pymoo.operators.survival.rank_and_crowding import RankAndCrowding
from pymoo.util import default_random_state
from pymoo.util.randomized_argsort import randomized_argsort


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
