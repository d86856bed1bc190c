"""The sorted duplicate elimination answers exactly as pymoo's full distance matrix does."""

from __future__ import annotations

import numpy as np
import pytest
from pymoo.core.duplicate import DefaultDuplicateElimination
from pymoo.core.population import Population

from catgait_core.problems.registry import make_problem
from service.jobs.spec import validate_job
from service.runner import algorithm
from service.runner.algorithm import Nsga2Driver
from service.runner.duplicates import SortedDuplicateElimination


def _population(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    X = rng.random((n, d)) * rng.choice([1e-6, 1e-2, 1.0, 30.0], size=d)
    k = n // 4
    X[rng.integers(0, n, k)] = X[rng.integers(0, n, k)]  # exact copies
    near = rng.integers(0, n, k)
    src = rng.integers(0, n, k)
    X[near] = X[src]
    cols = rng.integers(0, d, k)
    X[near, cols] += rng.choice([1e-18, 5e-17, 1e-16, 2e-16, 1e-15, 1e-9], size=k)  # near misses, both sides of ε
    return X


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("d", [3, 43, 2407])
def test_same_flags_as_pymoo(seed: int, d: int) -> None:
    rng = np.random.default_rng(seed)
    X = _population(rng, 60, d)
    other = np.vstack([_population(rng, 40, d), X[rng.integers(0, 60, 10)]])
    pop, oth = Population.new("X", X), Population.new("X", other)
    ref, fast = DefaultDuplicateElimination(), SortedDuplicateElimination()
    for o in (None, oth):
        a = ref._do(pop, o, np.full(len(X), False))
        b = fast._do(pop, o, np.full(len(X), False))
        assert a.any() and np.array_equal(a, b)
    assert [ind.X.tobytes() for ind in ref.do(pop, oth)] == [ind.X.tobytes() for ind in fast.do(pop, oth)]


def test_whole_runs_are_bit_identical(monkeypatch: pytest.MonkeyPatch) -> None:
    """Thesis settings (pc 0.3, pm 0.1) make many offspring parent copies: elimination does work."""
    spec = validate_job({"problem": "zdt1", "pop_size": 40, "generations": 12, "seed": 9,
                       "problem_config": {"n_var": 8}}).spec
    problem = make_problem("zdt1", n_var=8)

    def run() -> list[bytes]:
        d = Nsga2Driver(spec, problem)
        out = []
        for _ in range(spec.generations):
            X = d.ask()
            d.tell(np.array([problem.evaluate(x).objectives for x in X]), np.empty((len(X), 0)))
            st = d.capture()
            out.append(st.X.tobytes() + st.F.tobytes() + str(st.rng_state).encode())
        return out

    fast = run()
    monkeypatch.setattr(algorithm, "SortedDuplicateElimination", DefaultDuplicateElimination)
    assert run() == fast


def test_what_is_kept_of_a_population_follows_its_individuals() -> None:
    """The rows derived from a population are reused only while it holds the same genome arrays."""
    rng = np.random.default_rng(3)
    X = _population(rng, 50, 43)
    pop, oth = Population.new("X", X), Population.new("X", _population(rng, 40, 43))
    ref, fast = DefaultDuplicateElimination(), SortedDuplicateElimination()
    for step in range(5):
        for o in (oth, None, oth):  # the population, then another side, then the population again
            a = ref._do(pop, o, np.full(len(X), False))
            assert np.array_equal(a, fast._do(pop, o, np.full(len(X), False)))
        oth[step] = pop[10 + step]  # the same population object now holds a copy of an offspring
        assert ref._do(pop, oth, np.full(len(X), False))[10 + step]


@pytest.mark.parametrize("n", [40, 400])
def test_rows_with_equal_sums_are_compared_as_pymoo_does(n: int) -> None:
    """Permutations of one genome share their row sums: every row is a candidate of every other
    (at 400 rows more pairs than are gathered at once, so the row-by-row path answers)."""
    rng = np.random.default_rng(11)
    base = rng.random(6)
    X = np.array([rng.permutation(base) for _ in range(n)])
    X[rng.integers(0, n, n // 5), rng.integers(0, 6, n // 5)] += 1e-17  # a few near misses
    other = np.vstack([X[rng.integers(0, n, 10)], [rng.permutation(base) for _ in range(30)]])
    pop, oth = Population.new("X", X), Population.new("X", other)
    ref, fast = DefaultDuplicateElimination(), SortedDuplicateElimination()
    for o in (None, oth):
        a = ref._do(pop, o, np.full(n, False))
        assert a.any() and np.array_equal(a, fast._do(pop, o, np.full(n, False)))
