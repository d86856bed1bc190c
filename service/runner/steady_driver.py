"""NSGA-II for the steady-state loops: asked for any number of offspring, told any batch of evaluated
ones, on the survivors held as arrays (`Nsga2Driver`'s array path, which a step always takes)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from catgait_core.problems.base import Problem
from service.jobs.spec import JobSpec
from service.jobs.state import AlgorithmState
from service.runner.algorithm import Nsga2Driver

Key = tuple[int, int]  # (generation that created the offspring, its index there)


class SteadyDriver(Nsga2Driver):
    """NSGA-II asked for any number of offspring and told any batch of evaluated ones (module
    docstring); `capture()` and `restore()` as `Nsga2Driver`'s, the same state."""

    def __init__(self, spec: JobSpec, problem: Problem) -> None:
        super().__init__(spec, problem)
        if not self.on_arrays():
            raise TypeError("SteadyDriver runs NSGA-II's own operators on arrays only")

    def ask_step(self, m: int, gen: int | None = None) -> np.ndarray:
        """`m` offspring of step `gen` (default: the next step) from the current survivors (0 allowed
        near the end); `gen` is later than the next step when the ask runs ahead (`ask_ahead`)."""
        X = self._breed(m, self.next_gen if gen is None else gen)
        if len(X) < m:
            raise RuntimeError(f"NSGA-II mating produced {len(X)} of {m} offspring (duplicate elimination)")
        return X

    def tell_step(self, keys: np.ndarray, X: np.ndarray, F: np.ndarray, G: np.ndarray) -> None:
        """Survival over the survivors and this batch (keys: where each was created)."""
        self._survive(keys, X, F, G)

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
        driver = super().restore(spec, problem, state)
        assert isinstance(driver, SteadyDriver)
        return driver
