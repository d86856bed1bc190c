"""The coordinator's NSGA-II step, side by side: pymoo's own NSGA-II (its operators, mating loop and
survival on `Population`s of `Individual`s) against the runner's (`service/runner/algorithm.py`: the
same draws and answers on arrays), in one run, on the same generations.

    .venv/bin/python benchmarks/nsga2_step.py [--pop 1000] [--genes 43,2407] [--generations 6]

For each genome size both drivers run the same job (the thesis's pc 0.3, pm 0.1) generation by
generation, told the same objectives and constraints (a fixed function of the genomes, so fronts,
ties and infeasible individuals occur); every generation's offspring and survivors are checked equal
bit for bit, so the timings compare the same work. Prints, per genome size, the median CPU time of
`ask` and `tell` per 1000 offspring for each, and pymoo's over ours. 43 genes is the fixed-speed
genome (without its stride repair, which is the problem's and the same in both), 2407 the cpg-gru one.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

from catgait_core.problems.registry import make_problem
from service.jobs.spec import JobSpec
from service.runner.algorithm import Nsga2Driver

PROBLEM_BY_GENES = {43: "fixed-speed", 2407: "cpg-gru"}
# the fixed-speed problem's stride repair (≈ 0.5 ms per genome, the same in both drivers) is the
# problem's, not NSGA-II's: left out so the figures are the algorithm's
PROBLEM_CONFIG = {43: {"repair_stride": False}, 2407: {}}


def told(X: np.ndarray, n_obj: int, n_constr: int) -> tuple[np.ndarray, np.ndarray]:
    """Objectives and constraints as a fixed function of the genomes: fronts, ties, infeasibles."""
    s = np.round(X.sum(axis=1), 2)
    F = np.stack([s, -np.round((X**2).sum(axis=1), 2)] + [s * 0.5] * (n_obj - 2), axis=1)[:, :n_obj]
    G = np.array([np.round(np.sin(5.0 * s + j) - 0.6, 1) for j in range(n_constr)]).T.reshape(len(X), n_constr)
    return F, G


def use_pymoo_operators(driver: Nsga2Driver, spec: JobSpec) -> Nsga2Driver:
    """`driver` on pymoo's own NSGA-II: its SBX, PM, binary tournament, duplicate elimination,
    mating loop and survival (which the runner's array path replaces)."""
    from pymoo.algorithms.moo.nsga2 import binary_tournament
    from pymoo.core.duplicate import DefaultDuplicateElimination
    from pymoo.core.mating import Mating
    from pymoo.core.repair import NoRepair
    from pymoo.operators.crossover.sbx import SBX
    from pymoo.operators.mutation.pm import PM
    from pymoo.operators.selection.tournament import TournamentSelection
    from pymoo.operators.survival.rank_and_crowding import RankAndCrowding

    algo = driver.algorithm
    algo.mating = Mating(TournamentSelection(func_comp=binary_tournament), SBX(prob=spec.crossover_prob, eta=15),
                         PM(prob=spec.mutation_prob, eta=20), repair=NoRepair(),
                         eliminate_duplicates=DefaultDuplicateElimination(), n_max_iterations=100)
    algo.survival = RankAndCrowding()
    assert not driver.on_arrays()
    return driver


def run(genes: int, pop: int, generations: int) -> dict[str, list[float]]:
    """CPU seconds of each generation's ask and tell (after the initial one), both drivers."""
    name = PROBLEM_BY_GENES[genes]
    spec = JobSpec.model_validate({"problem": name, "pop_size": pop, "generations": generations + 1, "seed": 3,
                                   "problem_config": PROBLEM_CONFIG[genes]})
    problem = make_problem(name, **spec.problem_kwargs())
    ours, stock = Nsga2Driver(spec, problem), use_pymoo_operators(Nsga2Driver(spec, problem), spec)
    assert ours.on_arrays()
    times: dict[str, list[float]] = {"ours_ask": [], "ours_tell": [], "pymoo_ask": [], "pymoo_tell": []}
    for gen in range(1, generations + 2):
        out = []
        for label, d in (("ours", ours), ("pymoo", stock)):
            t = time.process_time()
            X = d.ask()
            t_ask = time.process_time() - t
            F, G = told(X, problem.n_obj, problem.n_constr)
            t = time.process_time()
            d.tell(F, G)
            t_tell = time.process_time() - t
            if gen > 1:
                times[f"{label}_ask"].append(t_ask / len(X) * 1000)
                times[f"{label}_tell"].append(t_tell / len(X) * 1000)
            out.append(d.capture())
        a, b = out
        if not (a.X.tobytes() == b.X.tobytes() and a.F.tobytes() == b.F.tobytes()
                and a.crowding.tobytes() == b.crowding.tobytes() and a.rng_state == b.rng_state):
            raise SystemExit(f"nsga2_step: generation {gen} differs between the drivers ({genes} genes)")
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=1000)
    ap.add_argument("--genes", default="43,2407", help="comma-separated: 43 (fixed-speed), 2407 (cpg-gru)")
    ap.add_argument("--generations", type=int, default=6, help="timed generations after the initial one")
    args = ap.parse_args(argv)
    try:
        sizes = [int(g) for g in args.genes.split(",")]
    except ValueError:
        sizes = []
    if not sizes or any(g not in PROBLEM_BY_GENES for g in sizes):
        print(f"nsga2_step: --genes takes {sorted(PROBLEM_BY_GENES)}, comma-separated", file=sys.stderr)
        return 2
    if args.pop < 4 or args.generations < 1:
        print("nsga2_step: --pop must be at least 4 and --generations at least 1", file=sys.stderr)
        return 2
    for genes in sizes:
        t = {k: statistics.median(v) for k, v in run(genes, args.pop, args.generations).items()}
        print(f"genes={genes} pop={args.pop} generations={args.generations} (ms CPU per 1000 offspring, median) "
              f"ask: pymoo={1000 * t['pymoo_ask']:.1f} ours={1000 * t['ours_ask']:.1f} "
              f"ratio={t['pymoo_ask'] / t['ours_ask']:.2f} "
              f"tell: pymoo={1000 * t['pymoo_tell']:.1f} ours={1000 * t['ours_tell']:.1f} "
              f"ratio={t['pymoo_tell'] / t['ours_tell']:.2f} identical=yes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
