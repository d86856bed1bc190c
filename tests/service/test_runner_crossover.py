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
