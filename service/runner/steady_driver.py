"""NSGA-II for the steady-state loops: asked for any number of offspring, told any batch of evaluated
ones, with the population held as arrays between steps.

A step reads and writes the whole population: the tournaments read every survivor's violation,
objectives, rank and crowding, duplicate elimination every genome, survival every individual of
survivors ∪ batch, the commit all of it again. Through pymoo's `Population` of `Individual`s each of
those reads is a Python attribute lookup per individual and key; at population 1000 that object
traffic, not the arithmetic, was most of the coordinator's time per step. Here the population is a
`PopulationArrays`; the ask is `ArrayMating.breed` and the tell `survival.survive`, which make pymoo's
random draws and give pymoo's answers (`tests/service/test_runner_mating.py` runs both against pymoo's
own NSGA-II, step by step, survivors, ranks, crowding and generator state). The initial population
is still asked and told through pymoo (`Nsga2Driver`), once per job.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from catgait_core.problems.base import Problem
from service.jobs.spec import JobSpec
from service.jobs.state import AlgorithmState
from service.runner.algorithm import DeterminismError, Nsga2Driver
from service.runner.mating import ArrayMating
from service.runner.survival import ArrayRankAndCrowding, PopulationArrays, survive

Key = tuple[int, int]  # (generation that created the offspring, its index there)


class SteadyDriver(Nsga2Driver):
    """NSGA-II asked for any number of offspring and told any batch of evaluated ones (module
    docstring); `capture()` and `restore()` as `Nsga2Driver`'s, the same state."""

    def __init__(self, spec: JobSpec, problem: Problem) -> None:
        super().__init__(spec, problem)
        mating, survival = self.algorithm.mating, self.algorithm.survival
        if not (isinstance(mating, ArrayMating) and mating.on_arrays() and type(survival) is ArrayRankAndCrowding):
            raise TypeError("SteadyDriver runs NSGA-II's own operators on arrays only")
        self._pop: PopulationArrays | None = None  # None: the population is pymoo's (initial generation)
        self._asked: tuple[int, np.ndarray] | None = None

    def _arrays(self) -> PopulationArrays:
        if self._pop is None:
            st = Nsga2Driver.capture(self)
            self._pop = PopulationArrays(st.X, st.F, st.G, st.CV, st.rank, st.crowding, st.origin)
        return self._pop

    def tell(self, F: np.ndarray, G: np.ndarray) -> None:
        """The initial population's tell, through pymoo."""
        super().tell(F, G)
        self._pop = None

    def ask_step(self, m: int, gen: int | None = None) -> np.ndarray:
        """`m` offspring of step `gen` (default: the next step) from the current survivors (0 allowed
        near the end); `gen` is later than the next step when the ask runs ahead (`ask_ahead`)."""
        gen = self.next_gen if gen is None else gen
        algo, n_var = self.algorithm, self.problem.n_var
        if m == 0:
            X = np.empty((0, n_var))
        else:
            pop = self._arrays()
            X = algo.mating.breed(self._shape, pop.columns(), pop.rows(), m, algo, algo.random_state)
            if len(X) < m:
                raise RuntimeError(f"NSGA-II mating produced {len(X)} of {m} offspring (duplicate elimination)")
            X = np.array(X, dtype=np.float64).reshape(len(X), n_var)
            if gen > 1:
                X = self.problem.vary(X, algo.random_state)
            X = np.asarray(np.clip(self.problem.repair(X), self.problem.xl, self.problem.xu), dtype=np.float64)
        self._asked = (gen, X)
        return X.copy()

    def replace_offspring(self, X: np.ndarray) -> None:
        """Check the stored offspring equal what was asked (also when a step near the end asks none)."""
        assert self._asked is not None
        gen, asked = self._asked
        stored = np.ascontiguousarray(X, dtype=np.float64).reshape(-1, self.problem.n_var)
        if asked.shape != stored.shape or asked.tobytes() != stored.tobytes():
            raise DeterminismError(
                f"step {gen}: restored algorithm asked for offspring that differ from the stored ones"
            )

    def tell_step(self, keys: np.ndarray, X: np.ndarray, F: np.ndarray, G: np.ndarray) -> None:
        """Survival over the survivors and this batch (keys: where each was created)."""
        n, problem, algo = len(keys), self.problem, self.algorithm
        batch = PopulationArrays.evaluated(
            np.asarray(X, dtype=np.float64).reshape(n, problem.n_var),
            np.asarray(F, dtype=np.float64).reshape(n, problem.n_obj),
            np.asarray(G, dtype=np.float64).reshape(n, problem.n_constr),
            np.asarray(keys, dtype=np.int64).reshape(n, 2),
        )
        merged = self._arrays().concat(batch)  # `Population.merge(pop, infills)`
        self._pop = survive(algo.survival, merged, algo.pop_size, problem.n_constr > 0, algo.random_state)
        algo.evaluator.n_eval += n  # what pymoo's evaluator counts for a batch it has not seen
        algo.n_iter += 1  # `Algorithm.advance` after survival
        self._asked = None

    def capture(self) -> AlgorithmState:
        if self._pop is None:
            return super().capture()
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

    def capture_step(self, applied: list[Key], inflight: list[Key], ahead: int | None = None) -> AlgorithmState:
        """`capture()` plus the step's bookkeeping, stored with the RNG state (`steady` key); `ahead`:
        how many offspring of the next step were already asked and stored (`ask_ahead` only)."""
        st = self.capture()
        book: dict[str, Any] = {"applied": [list(k) for k in applied], "inflight": [list(k) for k in inflight]}
        if ahead is not None:
            book["ahead"] = int(ahead)
        return replace(st, rng_state={**st.rng_state, "steady": book})

    @classmethod
    def restore(cls, spec: JobSpec, problem: Problem, state: AlgorithmState) -> SteadyDriver:
        """A driver that continues exactly where `state` was captured (its `steady` bookkeeping aside)."""
        driver = cls(spec, problem)
        algo, n = driver.algorithm, len(state.X)
        driver._pop = PopulationArrays(
            state.X.astype(np.float64), state.F.astype(np.float64).reshape(n, problem.n_obj),
            state.G.astype(np.float64).reshape(n, problem.n_constr), state.CV.astype(np.float64).reshape(n, 1),
            state.rank.astype(np.int64), state.crowding.astype(np.float64), state.origin.astype(np.int64).reshape(n, 2),
        )
        algo.pop, algo.off = None, None
        algo.is_initialized = True
        algo.n_iter = state.n_iter
        algo.evaluator.n_eval = state.n_eval
        algo.random_state.bit_generator.state = {k: v for k, v in state.rng_state.items() if k != "steady"}
        return driver
