"""pymoo's NSGA-II mating loop run on genome arrays, with pymoo's offspring and pymoo's random draws.

`pymoo.core.infill.InfillCriterion.do` repeats select → cross → mutate → repair → drop duplicates
until it has enough offspring. With the thesis's low crossover and mutation probabilities most
children are copies of a parent, so at population 1000 that loop runs ≈ 15–17 rounds per generation,
and every round builds `Individual` objects for its matings, parents and children, reads their genomes
back one by one, and merges populations: most of the coordinator's `ask` (≈ 85 ms per 1000
offspring of 43 genes, ≈ 1 s of 2407) was that object traffic, not arithmetic.

`ArrayMating` runs the same rounds on arrays: the same calls to the generator, with the same sizes, in
the same order; the arithmetic is pymoo's own (`random_permutations`) or the runner's bit-for-bit
equivalents of its SBX, polynomial mutation, tournament and duplicate test (`crossover.py`,
`mutation.py`, `tournament.py`, `duplicates.py`); only the finished offspring become a `Population`
(`do`), or none at all (`breed`, the steady-state driver's). It takes this
path only for the operators it knows to be those (NSGA-II's defaults as the runner builds them) and
hands any other combination to pymoo's loop. `tests/service/test_runner_mating.py` compares the two
over whole runs, offspring and generator state, generational and steady-state.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pymoo.core.duplicate import default_attr
from pymoo.core.mating import Mating
from pymoo.core.population import Population
from pymoo.core.repair import NoRepair
from pymoo.core.variable import get
from pymoo.operators.mutation.pm import PM
from pymoo.operators.selection.tournament import TournamentSelection
from pymoo.util.misc import random_permutations

from service.runner.crossover import KeptSBX
from service.runner.duplicates import SortedDuplicateElimination, _Rows
from service.runner.mutation import mutate_kept
from service.runner.tournament import ArrayTournament, _Columns, binary_tournament


class ArrayMating(Mating):  # type: ignore[misc]  # pymoo has no type hints
    """`Mating` whose rounds run on genome arrays (module docstring)."""

    def on_arrays(self) -> bool:
        """Whether every operator is one whose array form is known to give pymoo's answers."""
        sel, cx, mut = self.selection, self.crossover, self.mutation
        return (
            type(sel) is TournamentSelection and isinstance(sel.func_comp, ArrayTournament) and sel.pressure == 2
            and type(cx) is KeptSBX and cx.vtype is None and cx.repair is None and cx.n_parents == 2
            and type(mut) is PM and mut.vtype is None and mut.repair is None and not mut.at_least_once
            and type(self.repair) is NoRepair
            and type(self.eliminate_duplicates) is SortedDuplicateElimination
            and self.eliminate_duplicates.func is default_attr
        )

    def do(self, problem: Any, pop: Any, n_offsprings: int, random_state: Any = None,
           n_max_iterations: int | None = None, algorithm: Any = None, **kwargs: Any) -> Population:
        if algorithm is None or random_state is None or len(pop) == 0 or not self.on_arrays():
            return super().do(problem, pop, n_offsprings, random_state=random_state,
                              n_max_iterations=n_max_iterations, algorithm=algorithm, **kwargs)
        columns = _Columns.of(pop)
        parents = self.eliminate_duplicates._rows_of(pop)  # the population's genomes as the test reads them
        off = self.breed(problem, columns, parents, n_offsprings, algorithm, random_state, n_max_iterations)
        return Population.new("X", off) if len(off) else Population.create()

    def breed(self, problem: Any, columns: _Columns, parents: _Rows, n_offsprings: int, algorithm: Any,
              random_state: np.random.Generator, n_max_iterations: int | None = None) -> np.ndarray:
        """`InfillCriterion.do`'s rounds on a population given as arrays (what the tournaments read of
        it, and its genomes): the offspring genomes (fewer if the rounds ran out)."""
        if n_max_iterations is None:
            n_max_iterations = self.n_max_iterations
        off = np.empty((n_offsprings, problem.n_var))  # filled round by round, as pymoo merges them
        # every round's parents are rows of this population: if none of its genes is outside the
        # bounds (by the clamps' own tests), the operators' clamps of whole rows change only the genes
        # they computed, and need to look at no other
        in_bounds = not (np.any(parents.Y < problem.xl) or np.any(parents.Y > problem.xu))
        n_off, off_rows = 0, None
        n_infills = 0
        while n_off < n_offsprings:
            n_remaining = n_offsprings - n_off
            children, changed = self._round(problem, parents.Y, columns, n_remaining, algorithm, random_state,
                                            in_bounds)
            new = self._unique(children, parents, off_rows, changed)
            if len(new.Y) > n_remaining:  # more than needed: the first ones (pymoo's truncation)
                new = new.take(np.arange(len(new.Y)) < n_remaining)
            k = len(new.Y)
            off[n_off : n_off + k] = new.Y
            n_off += k
            off_rows = new if off_rows is None else off_rows.extended(new, off[:n_off])
            n_infills += 1
            if n_infills >= n_max_iterations:
                break
        return off[:n_off]

    def _round(self, problem: Any, Xpop: np.ndarray, columns: _Columns, n_remaining: int, algorithm: Any,
               random_state: np.random.Generator, in_bounds: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """`Mating._do` on arrays: tournament selection, SBX, then polynomial mutation. `in_bounds`:
        no gene of `Xpop` is outside the problem's bounds (so neither is any child SBX makes).
        Returns the children and which of them may differ from their parent (False: a copy of it)."""
        cx, mut = self.crossover, self.mutation
        n_matings = math.ceil(n_remaining / cx.n_offsprings)
        # TournamentSelection._do
        n_random = n_matings * cx.n_parents * self.selection.pressure
        n_perms = math.ceil(n_random / len(Xpop))
        P = random_permutations(n_perms, len(Xpop), random_state=random_state)[:n_random]
        P = np.reshape(P, (n_matings * cx.n_parents, self.selection.pressure))
        S = binary_tournament(None, P, algorithm, columns=columns).reshape(n_matings, cx.n_parents)
        # Crossover.do: parents' genomes as (parent, mating, gene), a fresh array the children are made in
        crossed = np.zeros(n_matings, dtype=bool)
        X = cx.cross(problem, Xpop[S.T], random_state=random_state, algorithm=algorithm, overwrite=True,
                     in_bounds=in_bounds, changed=crossed)
        # each mating's two children are rows m and n_matings + m (all first children, then all second)
        changed = np.tile(crossed, 2) if len(X) == 2 * n_matings else np.ones(len(X), dtype=bool)
        # Mutation.do with PolynomialMutation._do, its arithmetic for the offspring that keep it
        X = mutate_kept(X, problem.xl, problem.xu, get(mut.eta, size=len(X)), mut.get_prob_var(problem, size=len(X)),
                        get(mut.prob, size=len(X)), random_state, overwrite=True, in_bounds=in_bounds, changed=changed)
        return X, changed

    def _unique(self, new: np.ndarray, parents: _Rows, off: _Rows | None, changed: np.ndarray | None = None) -> _Rows:
        """`DuplicateElimination.do(new, pop, off)`: drop the duplicates among `new`, then those of the
        population, then those of the offspring kept so far (each test skipped as pymoo skips it).

        `changed` False marks a child known to be a copy of its parent, a row of the population. With
        finite genomes that copy is at distance 0 from the population, so pymoo drops it, and any row
        within `epsilon` of it is as close to that parent and dropped too: taking the copies out
        before the tests leaves the same rows in the same order, without testing the copies (most of
        the children at the thesis's low crossover and mutation probabilities)."""
        dup = self.eliminate_duplicates
        flag = dup.flag
        if changed is not None and len(new) and parents.finite and dup.epsilon >= 0 and not changed.all():
            new = new[changed]
        rows = _Rows.of(new)
        if len(new) == 0:
            return rows
        rows = rows.take(~flag(rows, None, np.full(len(rows.Y), False)))
        for other in (parents, off):
            if other is None or len(other.Y) == 0:
                continue
            if len(rows.Y) == 0:
                break
            rows = rows.take(~flag(rows, other, np.full(len(rows.Y), False)))
        return rows
