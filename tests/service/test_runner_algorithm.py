"""NSGA-II state as plain arrays: capture -> bytes/JSON -> restore continues bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from catgait_core.problems.base import Evaluation, Problem
from catgait_core.problems.registry import make_problem
from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.runner.algorithm import DeterminismError, Nsga2Driver
from service.storage.arrays import pack, rng_state_from_json, rng_state_to_json, unpack


def _roundtrip(st: AlgorithmState) -> AlgorithmState:
    arrays = {k: unpack(pack(getattr(st, k))) for k in ("X", "F", "G", "CV", "rank", "crowding", "origin")}
    rng = rng_state_from_json(rng_state_to_json(st.rng_state))
    return AlgorithmState(gen=st.gen, rng_state=rng, n_iter=st.n_iter, n_eval=st.n_eval, **arrays)


@pytest.mark.parametrize("seed", [0, 1, 123456789])
def test_restore_at_every_generation_reproduces_the_run(seed: int) -> None:
    spec = validate_job(
        {"problem": "zdt3", "pop_size": 16, "generations": 12, "seed": seed, "problem_config": {"n_var": 6}}
    ).spec
    problem = make_problem("zdt3", n_var=6)

    def step(d: Nsga2Driver) -> None:
        X = d.ask()
        d.tell(np.array([problem.evaluate(x).objectives for x in X]), np.empty((len(X), 0)))

    ref = Nsga2Driver(spec, problem)
    states = []
    for _ in range(12):
        step(ref)
        states.append(ref.capture())
    for cut in range(1, 12):
        d = Nsga2Driver.restore(spec, problem, _roundtrip(states[cut - 1]))
        assert d.next_gen == cut + 1
        for _ in range(cut, 12):
            step(d)
        end = d.capture()
        assert end.X.tobytes() == states[-1].X.tobytes(), f"cut {cut}"
        assert end.F.tobytes() == states[-1].F.tobytes(), f"cut {cut}"
        assert end.n_eval == states[-1].n_eval


def test_pack_roundtrip_and_rng_json_keep_128_bit_ints() -> None:
    for arr in (
        np.array([[1.0, np.inf], [-0.0, 5e-324]]),
        np.arange(6, dtype=np.int64).reshape(3, 2),
        np.empty((4, 0)),
        np.array([True, False]),
    ):
        back = unpack(pack(arr))
        assert back.dtype == arr.dtype and back.shape == arr.shape and back.tobytes() == arr.tobytes()
    state = np.random.Generator(np.random.PCG64(7)).bit_generator.state
    assert state["state"]["state"] > 2**64
    assert rng_state_from_json(rng_state_to_json(state)) == state


def test_different_offspring_after_restore_is_detected() -> None:
    data = {"problem": "zdt1", "pop_size": 8, "generations": 3, "seed": 5, "problem_config": {"n_var": 4}}
    spec = validate_job(data).spec
    problem = make_problem("zdt1", n_var=4)
    d = Nsga2Driver(spec, problem)
    X = d.ask()
    with pytest.raises(DeterminismError):
        d.replace_offspring(X + 1e-12)
    d.replace_offspring(X.copy())


class _OSY(Problem):
    """pymoo's OSY (6 variables, 6 constraints, mostly infeasible at first) behind the catgait contract."""

    name = "osy"
    objective_names = ("f1", "f2")
    constraint_names = tuple(f"g{i}" for i in range(6))

    def __init__(self) -> None:
        from pymoo.problems import get_problem

        super().__init__()
        self._p = get_problem("osy")
        self.xl, self.xu = np.asarray(self._p.xl, float), np.asarray(self._p.xu, float)
        self.var_names = tuple(f"x{i}" for i in range(6))

    def _evaluate(self, x: np.ndarray) -> Evaluation:
        F, G = self._p.evaluate(x[None, :], return_values_of=["F", "G"])
        return Evaluation(objectives=F[0], constraints=G[0])


def test_constrained_problem_with_infeasible_survivors_resumes_exactly() -> None:
    spec = validate_job({"problem": "zdt1", "pop_size": 40, "generations": 10, "seed": 2}).spec
    problem = _OSY()

    def step(d: Nsga2Driver) -> None:
        X = d.ask()
        evs = [problem.evaluate(x) for x in X]
        d.tell(np.array([e.objectives for e in evs]), np.array([e.constraints for e in evs]))

    ref = Nsga2Driver(spec, problem)
    states = []
    for _ in range(10):
        step(ref)
        states.append(ref.capture())
    assert any((st.rank < 0).any() for st in states), "no infeasible survivor: the test would prove nothing"
    assert any((st.rank >= 0).any() for st in states)
    for cut in range(1, 10):
        d = Nsga2Driver.restore(spec, problem, _roundtrip(states[cut - 1]))
        for _ in range(cut, 10):
            step(d)
        assert d.capture().X.tobytes() == states[-1].X.tobytes(), f"cut {cut}"
        assert d.capture().F.tobytes() == states[-1].F.tobytes(), f"cut {cut}"
