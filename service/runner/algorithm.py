"""pymoo's NSGA-II driven through ask/tell, with its whole state as plain arrays.

After the initial population the survivors are held as arrays too (`PopulationArrays`): every
generation reads and writes the whole population (the tournaments every survivor's violation,
objectives, rank and crowding, duplicate elimination every genome, survival every individual of
survivors ∪ offspring, the commit all of it again), and through pymoo's `Population` of
`Individual`s each of those reads is a Python attribute lookup per individual and key; at population
1000 that object traffic, not the arithmetic, was most of the coordinator's time. The ask is then
`ArrayMating.breed` and the tell `survival.survive`, which make pymoo's random draws and give pymoo's
answers (`tests/service/test_runner_mating.py` runs them against pymoo's own NSGA-II, generation by
generation and step by step: offspring, survivors, ranks, crowding and generator state). The
initial population is asked and told through pymoo's objects, once per job.

Resume must be bit-identical. Measured on pymoo 0.6.2 (32/32 cuts over 8 seeds): restoring X, F, G, CV,
rank, crowding, the PCG64 bit-generator state of `algorithm.random_state`, n_iter and n_eval reproduces
every later generation exactly; recomputing rank/crowding or re-seeding does not. `capture()` returns
exactly that set and `restore()` rebuilds an algorithm from it, so the database never holds a pickle.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.population import Population
from pymoo.core.problem import Problem as PymooProblem
from pymoo.core.repair import NoRepair
from pymoo.core.termination import NoTermination
from pymoo.operators.mutation.pm import PM
from pymoo.operators.survival.rank_and_crowding import RankAndCrowding
from pymoo.problems.static import StaticProblem

from catgait_core.problems.base import Problem
from service.jobs.spec import JobSpec
from service.jobs.state import AlgorithmState
from service.runner.crossover import KeptSBX
from service.runner.duplicates import SortedDuplicateElimination
from service.runner.mating import ArrayMating
from service.runner.survival import PopulationArrays, survive
from service.runner.tournament import tournament_selection


class DeterminismError(RuntimeError):
    """A restored algorithm asked for offspring that differ from the ones stored before the crash."""


class _Shape(PymooProblem):
    """Bounds and sizes only: evaluation happens outside pymoo (the evaluator seam)."""

    def __init__(self, problem: Problem) -> None:
        super().__init__(
            n_var=problem.n_var,
            n_obj=problem.n_obj,
            n_ieq_constr=problem.n_constr,
            xl=np.asarray(problem.xl, dtype=np.float64),
            xu=np.asarray(problem.xu, dtype=np.float64),
        )

    def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
        raise RuntimeError("evaluation goes through the evaluator seam, not pymoo")


class _NSGA2(NSGA2):  # type: ignore[misc]  # pymoo has no type hints
    """pymoo's NSGA-II, its optimum after each tell found by reading each individual once:
    `NSGA2._set_optimum` goes through `Population.get`'s generic per-key lookup (same arrays)."""

    def _set_optimum(self, **kwargs: Any) -> None:
        pop = self.pop
        if not np.any(np.array([ind.FEAS for ind in pop])):  # `has_feasible(pop)`
            self.opt = pop[[np.argmin(np.array([ind.CV for ind in pop]))]]
        else:
            self.opt = pop[np.array([ind.get("rank") for ind in pop]) == 0]


class Nsga2Driver:
    """Ask for offspring X, tell their F and G, capture/restore the state between generations."""

    def __init__(self, spec: JobSpec, problem: Problem) -> None:
        self.spec = spec
        self.problem = problem
        self._shape = _Shape(problem)
        dedup = SortedDuplicateElimination()  # pymoo's answers, far fewer distances
        self.algorithm = _NSGA2(
            pop_size=spec.pop_size,
            # pymoo's mating loop on genome arrays, with its binary tournament decided on arrays and
            # its SBX computing the children of kept matings only
            mating=ArrayMating(tournament_selection(), KeptSBX(prob=spec.crossover_prob, eta=15),
                               PM(prob=spec.mutation_prob, eta=20), repair=NoRepair(),
                               eliminate_duplicates=dedup, n_max_iterations=100),
            eliminate_duplicates=dedup,
            output=None,
            seed=spec.seed,
            termination=NoTermination(),
        )
        self.algorithm.setup(self._shape, termination=NoTermination(), seed=spec.seed, verbose=False)
        self._off: Population | None = None  # the last ask's offspring, on pymoo's path
        # after the initial population, on the array path: the survivors as arrays (None until the
        # first ask after pymoo's tell of generation 1) and the last ask (its step, its genomes)
        self._pop: PopulationArrays | None = None
        self._asked: tuple[int, np.ndarray] | None = None

    def on_arrays(self) -> bool:
        """Whether generations after the first run on arrays: NSGA-II's own operators, as built here
        (`mating.py`, `survival.py`); a driver given other operators runs pymoo's objects throughout."""
        mating, survival = self.algorithm.mating, self.algorithm.survival
        return isinstance(mating, ArrayMating) and mating.on_arrays() and type(survival) is RankAndCrowding

    def _arrays(self) -> PopulationArrays:
        if self._pop is None:  # pymoo's population after its tell of the initial generation
            self._pop = PopulationArrays.of_state(self._capture_pymoo(), self.problem.n_obj, self.problem.n_constr)
        return self._pop

    def _breed(self, m: int, gen: int) -> np.ndarray:
        """`m` offspring (fewer if duplicate elimination ran out) of step `gen` from the survivors as
        arrays, varied and repaired as `ask` does; remembered for `replace_offspring` and the tell."""
        algo, n_var = self.algorithm, self.problem.n_var
        if m == 0:
            X = np.empty((0, n_var))
        else:
            pop = self._arrays()
            X = algo.mating.breed(self._shape, pop.columns(), pop.rows(), m, algo, algo.random_state)
            X = np.array(X, dtype=np.float64).reshape(len(X), n_var)
            if len(X) and gen > 1:
                X = self.problem.vary(X, algo.random_state)
            if len(X):
                X = np.asarray(np.clip(self.problem.repair(X), self.problem.xl, self.problem.xu), dtype=np.float64)
        self._asked = (gen, X)
        return X.copy()

    def _survive(self, keys: np.ndarray, X: np.ndarray, F: np.ndarray, G: np.ndarray) -> None:
        """`algorithm.tell` on arrays: survival over the survivors and these evaluated offspring."""
        n, problem, algo = len(keys), self.problem, self.algorithm
        batch = PopulationArrays.evaluated(
            np.asarray(X, dtype=np.float64).reshape(n, problem.n_var),
            np.asarray(F, dtype=np.float64).reshape(n, problem.n_obj),
            np.asarray(G, dtype=np.float64).reshape(n, problem.n_constr),
            np.asarray(keys, dtype=np.int64).reshape(n, 2),
        )
        merged = self._arrays().concat(batch)  # `Population.merge(pop, infills)`
        self._pop = survive(algo.survival, merged, algo.pop_size, problem.n_constr > 0, algo.random_state)
        algo.evaluator.n_eval += n  # what pymoo's evaluator counts for offspring it has not seen
        algo.n_iter += 1  # `Algorithm.advance` after survival
        self._asked = None

    @property
    def next_gen(self) -> int:
        """The generation the next `ask()` produces (1 = the initial population)."""
        return 1 if not self.algorithm.is_initialized else int(self.algorithm.n_iter)

    def ask(self) -> np.ndarray:
        """Offspring genomes of the next generation (seed genomes first in gen 1 when asked)."""
        gen = self.next_gen
        if gen > 1 and self.on_arrays():
            X = self._breed(int(self.algorithm.n_offsprings), gen)
            if len(X) == 0:
                raise RuntimeError("NSGA-II produced no offspring (duplicate elimination exhausted)")
            return X
        off = self.algorithm.ask()
        if off is None or len(off) == 0:
            raise RuntimeError("NSGA-II produced no offspring (duplicate elimination exhausted)")
        X = np.array(off.get("X"), dtype=np.float64)
        if gen == 1 and self.spec.seed_with_reference:
            seeds = np.asarray(self.problem.seed_genomes(), dtype=np.float64).reshape(-1, self.problem.n_var)
            seeds = np.clip(seeds, self.problem.xl, self.problem.xu)
            X[: len(seeds)] = seeds[: len(X)]
            if self.spec.seed_spread > 0 and len(X) > len(seeds):
                # the rest of the first population: noisy copies of the seeds, drawn from the job's own
                # generator so the initial population is as reproducible as any later one
                rest = len(X) - len(seeds)
                base = seeds[np.arange(rest) % len(seeds)]
                span = self.problem.xu - self.problem.xl
                noise = self.algorithm.random_state.normal(0.0, self.spec.seed_spread, size=base.shape) * span
                X[len(seeds):] = np.clip(base + noise, self.problem.xl, self.problem.xu)
        if gen > 1:
            X = self.problem.vary(X, self.algorithm.random_state)
        X = np.clip(self.problem.repair(X), self.problem.xl, self.problem.xu)
        off.set("X", X)
        off.set("origin", np.column_stack([np.full(len(off), gen, dtype=np.int64), np.arange(len(off))]))
        self._off = off
        return X.copy()

    def replace_offspring(self, X: np.ndarray) -> None:
        """Check that the stored offspring equal what was just asked (they must, bit for bit)."""
        if self._asked is not None:
            asked = self._asked[1]
        else:
            assert self._off is not None
            asked = self._off.get("X")
        if asked.shape != X.shape or asked.tobytes() != np.ascontiguousarray(X, dtype=np.float64).tobytes():
            raise DeterminismError(
                f"generation {self.next_gen}: restored algorithm asked for offspring that differ from the "
                "stored ones; the run is not reproducible from its stored state"
            )

    def tell(self, F: np.ndarray, G: np.ndarray) -> None:
        """Hand the evaluated objectives/constraints of the last `ask()` back to NSGA-II."""
        if self._asked is not None:  # asked on the array path
            gen, X = self._asked
            self._survive(np.column_stack([np.full(len(X), gen, dtype=np.int64), np.arange(len(X))]), X, F, G)
            return
        off = self._off
        if off is None:
            raise RuntimeError("tell() without ask()")
        self._tell_evaluated(off, F, G)
        self._pop = None  # pymoo's population is the current one

    def _tell_evaluated(self, infills: Population, F: np.ndarray, G: np.ndarray) -> None:
        """Set the values computed outside pymoo on `infills` and run survival: how both the
        generational and the steady-state driver hand results back."""
        values: dict[str, Any] = {"F": np.asarray(F, dtype=np.float64).reshape(len(infills), -1)}
        if self.problem.n_constr:
            values["G"] = np.asarray(G, dtype=np.float64).reshape(len(infills), -1)
        self.algorithm.evaluator.eval(StaticProblem(self._shape, **values), infills)
        self.algorithm.tell(infills=infills)
        self._off = None

    def capture(self) -> AlgorithmState:
        """The state after the last `tell()` as plain arrays."""
        if self._pop is None:
            return self._capture_pymoo()
        algo, pop, n = self.algorithm, self._pop, len(self._pop)
        return AlgorithmState(
            gen=int(algo.n_iter) - 1,
            X=pop.X.copy(),
            F=pop.F.copy(),
            G=pop.G.reshape(n, self.problem.n_constr).copy(),
            CV=pop.CV.reshape(n, 1).copy(),
            rank=pop.rank.astype(np.int64),
            crowding=pop.crowding.astype(np.float64),
            origin=pop.origin.reshape(n, 2).astype(np.int64),
            rng_state=algo.random_state.bit_generator.state,
            n_iter=int(algo.n_iter),
            n_eval=int(algo.evaluator.n_eval),
        )

    def _capture_pymoo(self) -> AlgorithmState:
        algo = self.algorithm
        pop = algo.pop
        n = len(pop)
        return AlgorithmState(
            gen=int(algo.n_iter) - 1,
            X=np.array(pop.get("X"), dtype=np.float64),
            F=np.array(pop.get("F"), dtype=np.float64),
            G=np.array(pop.get("G"), dtype=np.float64).reshape(n, self.problem.n_constr),
            CV=np.array(pop.get("CV"), dtype=np.float64).reshape(n, 1),
            rank=np.array([-1 if r is None else r for r in pop.get("rank")], dtype=np.int64),
            crowding=np.array([np.nan if c is None else c for c in pop.get("crowding")], dtype=np.float64),
            origin=np.array(pop.get("origin"), dtype=np.int64).reshape(n, 2),
            rng_state=algo.random_state.bit_generator.state,
            n_iter=int(algo.n_iter),
            n_eval=int(algo.evaluator.n_eval),
        )

    @classmethod
    def restore(cls, spec: JobSpec, problem: Problem, state: AlgorithmState) -> Nsga2Driver:
        """An algorithm that continues exactly where `state` was captured."""
        driver = cls(spec, problem)
        algo = driver.algorithm
        if driver.on_arrays():  # the survivors as arrays: no pymoo population is built
            driver._pop = PopulationArrays.of_state(state, problem.n_obj, problem.n_constr)
            algo.pop = None
        else:
            algo.pop = _population(state, problem.n_constr)
        algo.off = None
        algo.is_initialized = True
        algo.n_iter = state.n_iter
        algo.evaluator.n_eval = state.n_eval
        algo.random_state.bit_generator.state = {k: v for k, v in state.rng_state.items() if k != "steady"}
        if algo.pop is not None:
            algo._set_optimum()
        return driver


def _population(state: AlgorithmState, n_constr: int) -> Population:
    """pymoo's population of the survivors a captured state holds."""
    n = len(state.X)
    G = state.G.reshape(n, n_constr)
    pop = Population.new("X", state.X.copy(), "F", state.F.copy(), "G", G.copy(), "CV", state.CV.reshape(n, 1).copy())
    # infeasible survivors were never ranked by pymoo (rank/crowding None): stored as -1 / NaN
    rank = [None if r < 0 else int(r) for r in state.rank]
    crowding = [None if np.isnan(c) else float(c) for c in state.crowding]
    pop.set("origin", state.origin.copy())
    for ind, r, c in zip(pop, rank, crowding, strict=True):
        ind.set("rank", r)
        ind.set("crowding", c)
    for ind in pop:
        ind.evaluated = {"F", "G", "H"}
    return pop
