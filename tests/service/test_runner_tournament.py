"""The array form of NSGA-II's binary tournament picks pymoo's winners with pymoo's random draws."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from pymoo.algorithms.moo.nsga2 import binary_tournament as pymoo_tournament
from pymoo.core.population import Population

from catgait_core.problems.registry import make_problem
from service.jobs.spec import validate_job
from service.runner import algorithm
from service.runner.algorithm import Nsga2Driver
from service.runner.tournament import binary_tournament


def _population(rng: np.random.Generator, n: int) -> Population:
    """Few distinct values, so ties in violation, objectives, rank and crowding are common."""
    F = rng.integers(0, 4, size=(n, 2)).astype(float)
    cv = np.where(rng.random(n) < 0.3, rng.integers(1, 3, n).astype(float), 0.0)
    pop = Population.new("X", rng.random((n, 3)), "F", F, "CV", cv[:, None])
    for ind, r, c in zip(pop, rng.integers(0, 3, n), rng.choice([0.5, 1.0, math.inf], n), strict=True):
        feasible = ind.CV[0] <= 0
        ind.set("rank", int(r) if feasible else None)
        ind.set("crowding", float(c) if feasible else None)
    return pop


@pytest.mark.parametrize("kind", ["comp_by_dom_and_crowding", "comp_by_rank_and_crowding"])
@pytest.mark.parametrize("seed", range(5))
def test_same_winners_and_draws_as_pymoo(seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    pop = _population(rng, 60)
    P = rng.integers(0, 60, size=(200, 2))
    ours, theirs = np.random.default_rng(100 + seed), np.random.default_rng(100 + seed)
    got = binary_tournament(pop, P, SimpleNamespace(tournament_type=kind, random_state=ours))
    want = pymoo_tournament(pop, P, SimpleNamespace(tournament_type=kind, random_state=theirs))
    assert got.dtype == want.dtype and np.array_equal(got, want)
    assert ours.bit_generator.state == theirs.bit_generator.state
    assert theirs.bit_generator.state != np.random.default_rng(100 + seed).bit_generator.state  # ties were drawn


def test_whole_runs_are_bit_identical(monkeypatch: pytest.MonkeyPatch) -> None:
    spec = validate_job({"problem": "zdt1", "pop_size": 40, "generations": 10, "seed": 4,
                         "problem_config": {"n_var": 6}}).spec
    problem = make_problem("zdt1", n_var=6)

    def run() -> list[bytes]:
        d = Nsga2Driver(spec, problem)
        out = []
        for _ in range(spec.generations):
            X = d.ask()
            F = np.round(np.array([problem.evaluate(x).objectives for x in X]), 1)  # ties on purpose
            d.tell(F, np.empty((len(X), 0)))
            st = d.capture()
            out.append(X.tobytes() + st.X.tobytes() + str(st.rng_state).encode())
        return out

    fast = run()
    from pymoo.operators.selection.tournament import TournamentSelection

    monkeypatch.setattr(algorithm, "tournament_selection", lambda: TournamentSelection(func_comp=pymoo_tournament))
    assert run() == fast
