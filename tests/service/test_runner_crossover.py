"""The runner's SBX (children of the kept matings only) gives pymoo's SBX offspring and leaves the
job's generator in pymoo's state, bit for bit, generation after generation: stored jobs resume."""

from __future__ import annotations

import numpy as np
import pytest
from pymoo.operators.crossover.sbx import SBX

from catgait_core.problems.registry import make_problem
from service.jobs.spec import JobSpec
from service.runner.algorithm import Nsga2Driver
from service.runner.crossover import KeptSBX


def _told(X: np.ndarray, n_obj: int, n_constr: int) -> tuple[np.ndarray, np.ndarray]:
    """Objectives and constraints as a fixed function of the genomes (fronts, ties and infeasibles)."""
    s = np.round(X.sum(axis=1), 2)
    F = np.stack([s, -np.round((X**2).sum(axis=1), 2)] + [s * 0.5] * (n_obj - 2), axis=1)[:, :n_obj]
    G = np.repeat(np.round(X[:, :1] - X[:, -1:], 3), n_constr, axis=1)
    return F, G


@pytest.mark.parametrize(
    ("problem", "config", "pop", "crossover_prob"),
    [("zdt1", {"n_var": 300}, 80, 0.3), ("zdt1", {"n_var": 30}, 40, 0.9), ("fixed-speed", {}, 60, 0.3)],
)
def test_kept_sbx_is_pymoos_sbx_bit_for_bit(problem: str, config: dict, pop: int, crossover_prob: float) -> None:
    spec = JobSpec.model_validate({"problem": problem, "problem_config": config, "pop_size": pop, "generations": 6,
                                   "seed": 13, "crossover_prob": crossover_prob})
    prob = make_problem(problem, **spec.problem_kwargs())
    ours, stock = Nsga2Driver(spec, prob), Nsga2Driver(spec, prob)
    assert isinstance(ours.algorithm.mating.crossover, KeptSBX)
    stock.algorithm.mating.crossover = SBX(prob=crossover_prob, eta=15)  # pymoo's own operator
    crossed = 0
    for _ in range(6):
        X, Y = ours.ask(), stock.ask()
        assert X.tobytes() == Y.tobytes()
        assert ours.algorithm.random_state.bit_generator.state == stock.algorithm.random_state.bit_generator.state
        F, G = _told(X, prob.n_obj, prob.n_constr)
        ours.tell(F, G)
        stock.tell(F, G)
        parents = ours.capture().X
        crossed += int((~np.isin(X, parents)).any(axis=1).sum())  # children with a gene no parent has
    assert crossed > pop  # SBX made new genes, so the children compared were computed, not copied
    assert ours.capture().X.tobytes() == stock.capture().X.tobytes()


@pytest.mark.parametrize("n_var", [5, 2407])
def test_children_made_in_the_parents_array_are_the_same(n_var: int) -> None:
    from pymoo.core.problem import Problem as PymooProblem

    rng = np.random.default_rng(n_var)
    xl, xu = -rng.random(n_var), rng.random(n_var) + 0.5
    xu[::7] = xl[::7]  # fixed genes never cross
    X = xl + (xu - xl) * rng.random((2, 60, n_var))
    X[1, ::5] = X[0, ::5]  # identical parents
    X[:, :, ::3] = xu[::3]  # on the bound
    X[0, 3, 1] = xu[1] + 1.0  # a parent outside the box: pymoo clamps the crossing children's genes
    problem = PymooProblem(n_var=n_var, n_obj=1, xl=xl, xu=xu)
    op = KeptSBX(prob=0.5, eta=15)
    a, b = np.random.default_rng(1), np.random.default_rng(1)
    ref = op.cross(problem, X.copy(), random_state=a)
    spent = X.copy()
    ours = op.cross(problem, spent, random_state=b, overwrite=True)
    assert ours.tobytes() == ref.tobytes()
    assert a.bit_generator.state == b.bit_generator.state
    assert np.shares_memory(ours, spent) and not np.array_equal(ours, X.reshape(-1, n_var))


@pytest.mark.parametrize("n_var", [5, 2407])
def test_children_of_parents_in_bounds_are_the_same_and_say_which_matings_changed(n_var: int) -> None:
    from pymoo.core.problem import Problem as PymooProblem

    rng = np.random.default_rng(n_var + 3)
    xl, xu = -rng.random(n_var), rng.random(n_var) + 0.5
    xu[::7] = xl[::7]
    X = xl + (xu - xl) * rng.random((2, 80, n_var))
    X[1, ::5] = X[0, ::5]  # identical parents: their matings change nothing
    X[:, :, 1::3] = xu[1::3]  # on the bound, which is in bounds
    X[0, 2, 2 % n_var] = np.nan  # neither below nor above: in bounds for the clamp
    problem = PymooProblem(n_var=n_var, n_obj=1, xl=xl, xu=xu)
    op = KeptSBX(prob=0.6, eta=15)
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    ref = op.cross(problem, X.copy(), random_state=a)
    changed = np.zeros(80, dtype=bool)
    spent = X.copy()
    ours = op.cross(problem, spent, random_state=b, overwrite=True, in_bounds=True, changed=changed)
    assert ours.tobytes() == ref.tobytes() and np.shares_memory(ours, spent)
    assert a.bit_generator.state == b.bit_generator.state
    before = X.reshape(-1, n_var)
    differs = ~np.all((ref == before) | (np.isnan(ref) & np.isnan(before)), axis=1).reshape(2, 80).any(axis=0)
    assert differs.any() and not (differs & ~changed).any() and not changed[::5].any()


@pytest.mark.parametrize("eta", [0.0, 1.0, 15.0])
def test_children_are_pymoos_for_every_eta(eta: float) -> None:
    """eta 0 and 1 give exponents (-1, 0.5) that numpy computes by other means when they are scalars."""
    from pymoo.core.population import Population
    from pymoo.core.problem import Problem as PymooProblem

    n_var, n = 40, 60
    rng = np.random.default_rng(7)
    xl, xu = -rng.random(n_var), rng.random(n_var) + 0.5
    pop = Population.new("X", xl + (xu - xl) * rng.random((n, n_var)))
    parents = rng.integers(0, n, size=(n // 2, 2))
    problem = PymooProblem(n_var=n_var, n_obj=1, xl=xl, xu=xu)
    a, b = np.random.default_rng(2), np.random.default_rng(2)
    ref = np.array([ind.X for ind in SBX(prob=0.9, eta=eta).do(problem, pop, parents, random_state=a)])
    X = np.swapaxes(np.array([[pop[i].X for i in m] for m in parents]), 0, 1)
    ours = KeptSBX(prob=0.9, eta=eta).cross(problem, X, random_state=b, overwrite=True, in_bounds=True)
    assert ours.tobytes() == ref.tobytes()
    assert a.bit_generator.state == b.bit_generator.state
