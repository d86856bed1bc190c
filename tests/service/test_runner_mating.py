"""The runner's NSGA-II (its mating loop, survival and population on arrays) gives pymoo's own
NSGA-II offspring and survivors and leaves the job's generator in pymoo's state, bit for bit, over
whole runs, generational and steady-state: stored jobs resume and replay."""

from __future__ import annotations

import numpy as np
import pytest
from pymoo.core.duplicate import DefaultDuplicateElimination
from pymoo.core.population import Population
from pymoo.operators.crossover.sbx import SBX
from pymoo.operators.mutation.pm import PM

from catgait_core.problems.registry import make_problem
from service.jobs.spec import JobSpec
from service.runner.algorithm import Nsga2Driver
from service.runner.mating import ArrayMating
from service.runner.steady import SteadyDriver
from tests.benchmarks.loader import load

_BENCH = load("benchmarks/nsga2_step.py")
# objectives and constraints as a fixed function of the genomes (fronts, ties, about three in four
# offspring infeasible by amounts that tie), and pymoo's own NSGA-II operators on a driver
_told, _stock = _BENCH.told, _BENCH.use_pymoo_operators


class _PymooSteady(Nsga2Driver):
    """The steady-state steps through pymoo's own objects: `algorithm.mating.do` on its population,
    a `Population` batch evaluated and told through `algorithm.tell` (the reference)."""

    def ask_step(self, m: int) -> np.ndarray:
        algo = self.algorithm
        off = algo.mating.do(self._shape, algo.pop, m, algorithm=algo, random_state=algo.random_state)
        X = self.problem.vary(np.array(off.get("X"), dtype=np.float64), algo.random_state)  # a step: gen > 1
        return np.clip(self.problem.repair(X), self.problem.xl, self.problem.xu)

    def tell_step(self, keys: np.ndarray, X: np.ndarray, F: np.ndarray, G: np.ndarray) -> None:
        batch = Population.new("X", np.asarray(X, dtype=np.float64).reshape(len(keys), -1))
        batch.set("origin", np.asarray(keys, dtype=np.int64).reshape(len(keys), 2))
        self._tell_evaluated(batch, F, G)


def _state(driver: Nsga2Driver) -> bytes:
    st = driver.capture()
    arrays = (st.X, st.F, st.G, st.CV, st.rank, st.crowding, st.origin)
    return b"".join(a.tobytes() for a in arrays) + str((st.gen, st.rng_state, st.n_iter, st.n_eval)).encode()


CASES = [
    ("zdt1", {"n_var": 300}, 80, 0.3, 0.1),
    ("zdt1", {"n_var": 30}, 40, 0.9, 0.9),
    ("zdt1", {"n_var": 4}, 30, 0.3, 0.05),  # few genes, copies everywhere: many rounds
    ("fixed-speed", {}, 60, 0.3, 0.1),  # constraints: infeasible offspring and survivors
]


@pytest.mark.parametrize(("problem", "config", "pop", "pc", "pm"), CASES)
def test_generational_runs_are_pymoos_bit_for_bit(problem: str, config: dict, pop: int, pc: float,
                                                   pm: float) -> None:
    spec = JobSpec.model_validate({"problem": problem, "problem_config": config, "pop_size": pop,
                                   "generations": 8, "seed": 21, "crossover_prob": pc, "mutation_prob": pm})
    prob = make_problem(problem, **spec.problem_kwargs())
    ours, stock = Nsga2Driver(spec, prob), _stock(Nsga2Driver(spec, prob), spec)
    assert isinstance(ours.algorithm.mating, ArrayMating) and ours.algorithm.mating.on_arrays()
    for gen in range(1, 9):
        X, Y = ours.ask(), stock.ask()
        assert X.tobytes() == Y.tobytes()
        assert ours.algorithm.random_state.bit_generator.state == stock.algorithm.random_state.bit_generator.state
        F, G = _told(X, prob.n_obj, prob.n_constr)
        ours.tell(F, G)
        stock.tell(F, G)
        assert _state(ours) == _state(stock)
        if gen in (1, 4):  # restored after the initial population and later: goes on the same
            ours = Nsga2Driver.restore(spec, prob, ours.capture())
    assert ours._pop is not None and stock._pop is None  # ours ran on arrays, the reference on pymoo's objects


@pytest.mark.parametrize(("problem", "config", "pop", "pc", "pm"), CASES)
def test_steady_state_steps_are_pymoos_bit_for_bit(problem: str, config: dict, pop: int, pc: float,
                                                    pm: float) -> None:
    """Steps of every size (odd ones too, and more than the population) through `ask_step`."""
    spec = JobSpec.model_validate({"problem": problem, "problem_config": config, "pop_size": pop,
                                   "generations": 8, "seed": 5, "crossover_prob": pc, "mutation_prob": pm,
                                   "steady_batch": 7})
    prob = make_problem(problem, **spec.problem_kwargs())
    ours, stock = SteadyDriver(spec, prob), _stock(_PymooSteady(spec, prob), spec)
    for d in (ours, stock):
        X = d.ask()
        d.tell(*_told(X, prob.n_obj, prob.n_constr))
    for step, m in enumerate([7, 1, 13, 2 * pop + 3, 7, 4, 2 * pop, 9]):
        X, Y = ours.ask_step(m), stock.ask_step(m)
        assert X.tobytes() == Y.tobytes() and len(X) == m
        keys = np.column_stack([np.full(m, step + 2), np.arange(m)])
        F, G = _told(X, prob.n_obj, prob.n_constr)
        ours.tell_step(keys, X, F, G)
        stock.tell_step(keys, Y, F, G)
        assert _state(ours) == _state(stock)
        if step == 3:  # a restored driver goes on as the one that was captured
            ours = SteadyDriver.restore(spec, prob, ours.capture())


def test_an_operator_it_does_not_know_goes_through_pymoos_loop() -> None:
    spec = JobSpec.model_validate({"problem": "zdt1", "problem_config": {"n_var": 6}, "pop_size": 20,
                                   "generations": 3, "seed": 2})
    prob = make_problem("zdt1", n_var=6)
    driver = Nsga2Driver(spec, prob)
    driver.algorithm.mating.crossover = SBX(prob=0.3, eta=15)  # pymoo's SBX, not the runner's
    assert not driver.algorithm.mating.on_arrays()
    driver.tell(*_told(driver.ask(), prob.n_obj, prob.n_constr))
    assert len(driver.ask()) == 20


@pytest.mark.parametrize("seed", range(4))
def test_a_round_drops_the_duplicates_pymoo_drops(seed: int) -> None:
    """Copies within the round, of the population and of earlier rounds' offspring, and near misses."""
    from service.runner.duplicates import _Rows

    rng = np.random.default_rng(seed)
    parents, off = rng.random((30, 5)), rng.random((12, 5))
    new = rng.random((40, 5))
    new[:8] = parents[rng.integers(0, 30, 8)]
    new[8:16] = off[rng.integers(0, 12, 8)]
    new[16:20] = new[20:24]
    new[24:28] = off[:4] + rng.choice([0.0, 5e-17, 1e-15], size=(4, 1))
    mating = Nsga2Driver(JobSpec.model_validate({"problem": "zdt1", "pop_size": 10, "generations": 2}),
                         make_problem("zdt1")).algorithm.mating
    ours = mating._unique(new, _Rows.of(parents), _Rows.of(off)).Y
    stock = DefaultDuplicateElimination().do(Population.new("X", new), Population.new("X", parents),
                                             Population.new("X", off))
    assert 10 < len(ours) < 35 and ours.tobytes() == np.array([ind.X for ind in stock]).tobytes()


@pytest.mark.parametrize("n_constr", [0, 1, 4, 13])
def test_violation_is_pymoos_per_individual(n_constr: int) -> None:
    from pymoo.core.individual import Individual, calc_cv

    from service.runner.survival import violation

    rng = np.random.default_rng(n_constr)
    G = rng.normal(size=(200, n_constr)) * rng.choice([1e-12, 1.0, 1e6], size=(200, 1))
    G[::7] = -0.0
    G[::11] = 0.0
    ref = np.array([[calc_cv(G=g, H=np.empty(0), config=Individual.default_config())] for g in G]).reshape(-1, 1)
    assert violation(G).tobytes() == ref.tobytes()


@pytest.mark.parametrize(("n", "n_var", "pm"), [(50, 3, 0.9), (40, 300, 0.1), (7, 2407, 1.0), (30, 5, 0.0)])
def test_mutation_is_pymoos_on_the_offspring_that_keep_it(n: int, n_var: int, pm: float) -> None:
    from pymoo.core.population import Population
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.core.variable import get

    from service.runner.mutation import mutate_kept

    rng = np.random.default_rng(n_var)
    xl, xu = -rng.random(n_var), rng.random(n_var) + 0.5
    xu[::9] = xl[::9]  # fixed genes are never mutated
    X = xl + (xu - xl) * rng.random((n, n_var))
    X[:, ::4] = xu[::4]  # on the bound: mutation may push it out, the clip brings it back
    problem = PymooProblem(n_var=n_var, n_obj=1, xl=xl, xu=xu)
    op = PM(prob=pm, eta=20)
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    ref = np.array([ind.X for ind in op.do(problem, Population.new("X", X.copy()), random_state=a)])
    ours = mutate_kept(X, xl, xu, get(op.eta, size=n), op.get_prob_var(problem, size=n), get(op.prob, size=n), b)
    assert ours.tobytes() == ref.tobytes()
    assert a.bit_generator.state == b.bit_generator.state
    assert pm == 0.0 or not np.array_equal(ours, X)


def test_mutation_made_in_the_offspring_array_is_the_same() -> None:
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.core.variable import get

    from service.runner.mutation import mutate_kept

    n, n_var = 40, 300
    rng = np.random.default_rng(2)
    xl, xu = -rng.random(n_var), rng.random(n_var) + 0.5
    X = xl + (xu - xl) * rng.random((n, n_var))
    X[::3, 7] = xu[7] + 2.0  # outside the box: the offspring that keep the mutation are clipped
    op = PM(prob=0.5, eta=20)
    problem = PymooProblem(n_var=n_var, n_obj=1, xl=xl, xu=xu)
    args = (xl, xu, get(op.eta, size=n), op.get_prob_var(problem, size=n), get(op.prob, size=n))
    a, b = np.random.default_rng(9), np.random.default_rng(9)
    ref = mutate_kept(X, *args, a)
    spent = X.copy()
    ours = mutate_kept(spent, *args, b, overwrite=True)
    assert ours.tobytes() == ref.tobytes() and ours is spent
    assert a.bit_generator.state == b.bit_generator.state and not np.array_equal(ref, X)


@pytest.mark.parametrize(("n_var", "pm"), [(300, 0.5), (2407, 1.0)])
def test_mutation_of_genomes_in_bounds_is_the_same_and_says_which_changed(n_var: int, pm: float) -> None:
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.core.variable import get

    from service.runner.mutation import mutate_kept

    n = 60
    rng = np.random.default_rng(n_var + 1)
    xl, xu = -rng.random(n_var), rng.random(n_var) + 0.5
    xu[::9] = xl[::9]
    X = xl + (xu - xl) * rng.random((n, n_var))
    X[:, ::4] = xu[::4]  # on the bound: in bounds by the clamp's tests, and pushed out by mutation
    X[:, 1::4] = xl[1::4]
    X[3, 5] = np.nan  # NaN is in bounds for the clamp (neither below nor above): left as it is
    op = PM(prob=pm, eta=20)
    problem = PymooProblem(n_var=n_var, n_obj=1, xl=xl, xu=xu)
    args = (xl, xu, get(op.eta, size=n), op.get_prob_var(problem, size=n), get(op.prob, size=n))
    a, b = np.random.default_rng(4), np.random.default_rng(4)
    ref = mutate_kept(X, *args, a)
    changed = np.zeros(n, dtype=bool)
    ours = mutate_kept(X.copy(), *args, b, overwrite=True, in_bounds=True, changed=changed)
    assert ours.tobytes() == ref.tobytes()
    assert a.bit_generator.state == b.bit_generator.state
    differs = ~np.all((ref == X) | (np.isnan(ref) & np.isnan(X)), axis=1)
    assert differs.any() and not (differs & ~changed).any()  # every changed genome is flagged


def test_copies_of_parents_left_out_before_the_duplicate_tests_leave_the_same_offspring() -> None:
    from service.runner.duplicates import _Rows

    spec = JobSpec.model_validate({"problem": "zdt1", "problem_config": {"n_var": 30}, "pop_size": 40,
                                   "generations": 3, "seed": 2})
    prob = make_problem("zdt1", **spec.problem_kwargs())
    mating = Nsga2Driver(spec, prob).algorithm.mating
    rng = np.random.default_rng(0)
    pop = rng.random((40, 30))
    parents = _Rows.of(pop)
    new = np.concatenate([pop[[3, 3, 7]], pop[[3]] + 1e-18, rng.random((4, 30)), pop[[9]]])
    new[5] = new[4]  # a duplicate among the new ones
    changed = np.array([False, False, False, True, True, True, True, True, False])
    assert mating._unique(new, parents, None, changed).Y.tobytes() == mating._unique(new, parents, None).Y.tobytes()
    with_nan = pop.copy()
    with_nan[3, 0] = np.nan  # a NaN genome is no duplicate of itself: its copies must stay
    nan_rows = _Rows.of(with_nan)
    copies = with_nan[[3, 3]]
    kept = mating._unique(copies, nan_rows, None, np.zeros(2, dtype=bool))
    assert len(kept.Y) == 2 and kept.Y.tobytes() == mating._unique(copies, nan_rows, None).Y.tobytes()


@pytest.mark.filterwarnings("ignore:invalid value encountered in power:RuntimeWarning")  # pymoo's own SBX
@pytest.mark.parametrize(("n_var", "pc", "pm"), [(4, 0.9, 0.9), (30, 0.3, 0.5)])
def test_a_population_outside_the_bounds_breeds_pymoos_offspring(n_var: int, pc: float, pm: float) -> None:
    """Genes beyond the bounds (a problem's repair may leave them there): pymoo clamps every crossed
    and every mutated child row whole, so children whose computed genes did not move still change."""
    import dataclasses

    from service.runner.algorithm import _population

    spec = JobSpec.model_validate({"problem": "zdt1", "problem_config": {"n_var": n_var}, "pop_size": 30,
                                   "generations": 5, "seed": 8, "crossover_prob": pc, "mutation_prob": pm})
    prob = make_problem("zdt1", **spec.problem_kwargs())
    first = Nsga2Driver(spec, prob)
    first.tell(*_told(first.ask(), prob.n_obj, prob.n_constr))
    st = first.capture()
    X = st.X.copy()
    X[::3, 1] = prob.xu[1] + 0.5
    X[1::4, 2] = prob.xl[2] - 0.25
    st = dataclasses.replace(st, X=X)
    ours = Nsga2Driver.restore(spec, prob, st)
    stock = _stock(Nsga2Driver.restore(spec, prob, st), spec)
    stock._pop, stock.algorithm.pop = None, _population(st, prob.n_constr)  # restored as a pymoo-operator driver is
    stock.algorithm._set_optimum()
    assert ours.on_arrays()
    for _ in range(3):
        A, B = ours.ask(), stock.ask()
        assert A.tobytes() == B.tobytes()
        assert ours.algorithm.random_state.bit_generator.state == stock.algorithm.random_state.bit_generator.state
        F, G = _told(A, prob.n_obj, prob.n_constr)
        ours.tell(F, G)
        stock.tell(F, G)
