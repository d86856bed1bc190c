"""Evaluation throughput of one fixed-speed generation: serial vs Ray (1 and 2 CPUs) vs pymoo + Pool(2).

The same population goes through four evaluators in one run:
- `SerialEvaluator` in this process (the reference: every other result is compared with it bit for bit);
- `RayEvaluator` on a private local Ray with 1 CPU, then on one with 2 CPUs;
- pymoo's own way: `minimize(NSGA2(sampling=X), ("n_gen", 1))`, which evaluates exactly the initial
  population, with `StarmapParallelization` over `multiprocessing.Pool(2)`. Its ElementwiseProblem
  keeps one FixedSpeedProblem (and PyBullet client) per pool process, so the baseline does not pay a
  reconnect per genome: the comparison is dispatch against dispatch.
Start-up (Ray, actors, pool, first problem build) is timed separately and not counted; each
evaluator gets one warm-up evaluation per process first. The population is the reference walk plus
small Gaussian perturbations of it, so most genomes walk the whole trial (uniform random genomes
are mostly rejected by the IK in milliseconds and would measure dispatch only). The load average is
printed with each figure: on a shared 2-core machine another busy process halves what 2 CPUs give.
Ray's workers run at nice 0 here, like the serial evaluator and the pool (Ray's default, 15, lets
any other process on the machine take their CPU and would measure the neighbours, not dispatch).

    .venv/bin/python benchmarks/scaling.py [--pop 100] [--seconds 5] [--repeats 1]
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import time
from typing import Any

import numpy as np
from pymoo.core.problem import ElementwiseProblem
from pymoo.parallelization import StarmapParallelization

from catgait_core import genome
from catgait_core.reference import reference_genome
from workers.base import EvalOutcome, EvalTask, ProblemSpec
from workers.local import SerialEvaluator, problem_from_spec


class FixedSpeedElementwise(ElementwiseProblem):
    """Our fixed-speed problem as a pymoo ElementwiseProblem (what a plain pymoo user would write)."""

    def __init__(self, spec: ProblemSpec, **kwargs: Any) -> None:
        self.spec = spec
        p = problem_from_spec(spec)
        super().__init__(n_var=p.n_var, n_obj=p.n_obj, n_ieq_constr=p.n_constr, xl=p.xl, xu=p.xu, **kwargs)

    def _evaluate(self, x: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
        ev = problem_from_spec(self.spec).evaluate(x)  # cached per process: the client is kept
        out["F"] = ev.objectives
        out["G"] = ev.constraints


def population(n: int, seed: int = 0, sigma: float = 0.005) -> np.ndarray:
    xl, xu = genome.bounds()
    rng = np.random.default_rng(seed)
    ref = reference_genome()
    rows = [ref] + [np.clip(ref + sigma * (xu - xl) * rng.standard_normal(ref.size), xl, xu) for _ in range(n - 1)]
    return np.array(rows)


def timed(evaluate: Any, spec: ProblemSpec, X: np.ndarray) -> tuple[float, dict[int, EvalOutcome]]:
    tasks = [EvalTask(i, x) for i, x in enumerate(X)]
    t0 = time.perf_counter()
    outcomes = {o.index: o for o in evaluate(spec, tasks)}
    return time.perf_counter() - t0, outcomes


def run_serial(spec: ProblemSpec, X: np.ndarray) -> tuple[float, dict[int, EvalOutcome], float]:
    ev = SerialEvaluator()
    t0 = time.perf_counter()
    list(ev.evaluate(spec, [EvalTask(0, X[0])]))  # builds the problem and its PyBullet client
    setup = time.perf_counter() - t0
    dt, outcomes = timed(ev.evaluate, spec, X)
    return dt, outcomes, setup


def run_ray(spec: ProblemSpec, X: np.ndarray, cpus: int) -> tuple[float, dict[int, EvalOutcome], float]:
    from workers.cluster import connect_ray
    from workers.ray_evaluator import RayEvaluator

    t0 = time.perf_counter()
    conn = connect_ray(num_cpus=cpus, worker_niceness=0)  # as serial and the pool: Ray's default is 15
    try:
        with RayEvaluator() as ev:
            workers = ev.wait_for_workers()
            assert len(workers) == cpus, workers
            list(ev.evaluate(spec, [EvalTask(i, X[i]) for i in range(cpus)]))  # one warm-up per actor
            setup = time.perf_counter() - t0
            dt, outcomes = timed(ev.evaluate, spec, X)
    finally:
        conn.close()
    return dt, outcomes, setup


def run_pymoo_pool(
    spec: ProblemSpec, X: np.ndarray, processes: int = 2
) -> tuple[float, dict[bytes, np.ndarray], float]:
    """Time `minimize` over one generation; return its objectives keyed by genome (survival reorders them)."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.optimize import minimize

    t0 = time.perf_counter()
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        problem = FixedSpeedElementwise(spec, elementwise_runner=StarmapParallelization(pool.starmap))
        problem.evaluate(np.repeat(X[:1], 2 * processes, axis=0))  # warm-up: a problem in every process
        setup = time.perf_counter() - t0
        t1 = time.perf_counter()
        res = minimize(problem, NSGA2(pop_size=len(X), sampling=X, eliminate_duplicates=False), ("n_gen", 1),
                       seed=1, save_history=False)
        dt = time.perf_counter() - t1
    assert res.pop is not None and len(res.pop) == len(X)
    return dt, {x.tobytes(): f for x, f in zip(res.pop.get("X"), res.pop.get("F"), strict=True)}, setup


def identical(outcomes: dict[int, EvalOutcome], reference: dict[int, EvalOutcome]) -> int:
    same = 0
    for i, ref in reference.items():
        o = outcomes.get(i)
        if o is not None and not o.failed and not ref.failed:
            a, b = o.evaluation, ref.evaluation
            same += a.objectives.tobytes() == b.objectives.tobytes() and (
                a.constraints.tobytes() == b.constraints.tobytes()
            )
    return same


def busy_fraction(outcomes: dict[int, EvalOutcome], wall_s: float, workers: int) -> float:
    """Time spent inside rollouts over the time the workers were available: 1.0 = no CPU ever idled."""
    return sum(o.duration_s for o in outcomes.values()) / (wall_s * workers)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=5.0, help="trial length of each rollout")
    ap.add_argument("--repeats", type=int, default=1, help="rounds over all evaluators (medians reported)")
    args = ap.parse_args()
    spec = ProblemSpec("fixed-speed", {"seconds": args.seconds})
    X = population(args.pop)
    names = ("serial", "ray-1cpu", "ray-2cpu", "pymoo-pool2")
    rates: dict[str, list[float]] = {k: [] for k in names}
    setups: dict[str, list[float]] = {k: [] for k in names}
    busy: dict[str, list[float]] = {k: [] for k in names[:3]}
    loads: dict[str, list[float]] = {k: [] for k in names}  # 1-min load average when each run started
    checks: list[str] = []
    for r in range(args.repeats):
        loads["serial"].append(os.getloadavg()[0])
        dt, reference, setup = run_serial(spec, X)
        rates["serial"].append(len(X) / dt)
        setups["serial"].append(setup)
        busy["serial"].append(busy_fraction(reference, dt, 1))
        for cpus in (1, 2):
            key = f"ray-{cpus}cpu"
            loads[key].append(os.getloadavg()[0])
            dt, outcomes, setup = run_ray(spec, X, cpus)
            rates[key].append(len(X) / dt)
            setups[key].append(setup)
            busy[key].append(busy_fraction(outcomes, dt, cpus))
            checks.append(f"round {r + 1} ray {cpus} cpu: {identical(outcomes, reference)}/{len(X)} bit-identical")
        loads["pymoo-pool2"].append(os.getloadavg()[0])
        dt, F, setup = run_pymoo_pool(spec, X)
        rates["pymoo-pool2"].append(len(X) / dt)
        setups["pymoo-pool2"].append(setup)
        same = sum(
            F.get(x.tobytes(), np.empty(0)).tobytes() == reference[i].evaluation.objectives.tobytes()
            for i, x in enumerate(X)
        )
        checks.append(f"round {r + 1} pymoo: {same}/{len(X)} bit-identical objectives")
    simulated = sum(bool(o.evaluation.metrics.get("simulated")) for o in reference.values())
    fell = sum(bool(o.evaluation.metrics.get("fell")) for o in reference.values())
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"fixed-speed generation: pop {len(X)}, {args.seconds:g} s trials, {args.repeats} round(s), "
          f"{simulated} simulated ({fell} fell early), {os.cpu_count()} cores; medians")
    for k, v in med.items():
        b = f"busy {statistics.median(busy[k]):4.2f}" if k in busy else "busy  n/a"
        print(f"  {k:12s} {v:8.2f} evaluations/s   {b}   load {statistics.median(loads[k]):4.1f}   "
              f"(setup {statistics.median(setups[k]):5.1f} s, not counted)")
    print(f"  ray-2cpu / serial       {med['ray-2cpu'] / med['serial']:6.2f}   (goal >= 1.8)")
    print(f"  ray-2cpu / pymoo-pool2  {med['ray-2cpu'] / med['pymoo-pool2']:6.2f}   (goal >= 1.0)")
    print(f"  ray-1cpu / serial       {med['ray-1cpu'] / med['serial']:6.2f}   (dispatch overhead on one CPU)")
    print("  busy = time inside rollouts / (wall time x workers); load = 1-min load average at the start")
    for line in checks:
        print(f"  {line}")


if __name__ == "__main__":
    main()
