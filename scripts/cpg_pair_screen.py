"""Screen library gaits as CPG anchor pairs: each gait and each pair's 43-vector midway as fixed-speed walks.

    .venv/bin/python scripts/cpg_pair_screen.py NAME NAME ... [--seconds 8]

NAME: gait library entries (`catgait gaits`). Per gait: planned speed, cycle period and duty factors,
then its fixed-speed rollout over `--seconds` (the reference an initialised genome is compared with:
mean speed, Γ_T, sideways drift, feasibility). Per pair: the same for the 43-vector midway, which is
the fit's `--between 0.5` target; a pair whose midway falls gives the fit a target that is no walk.
The numbers go to docs/cpg.md §7.6 with this command.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.gaits import library_gait


def describe(problem, x: np.ndarray) -> str:  # type: ignore[no-untyped-def]
    p, ev = fixed_genome.decode(x), problem.evaluate(x)
    fall = f"falls at {ev.metrics['fall_time']:.2f} s" if ev.metrics["fell"] else "walks"
    return (f"v {p.speed:.3f} T_c {p.cycle_period:.3f} duty {np.round(p.duty, 2).tolist()} | {fall}, speed "
            f"{-ev.objectives[1]:.3f} Γ_T {ev.objectives[0]:.2f} drift {ev.metrics['lateral_drift']:.2f} m "
            f"feasible {ev.feasible}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="+")
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args()
    problem = make_problem("fixed-speed", seconds=args.seconds)
    xs = {n: library_gait(n).x for n in args.names}
    for n, x in xs.items():
        print(f"{n:12s} {describe(problem, x)}", flush=True)
    for a, b in itertools.combinations(args.names, 2):
        print(f"{a}/{b} midway {describe(problem, 0.5 * (xs[a] + xs[b]))}", flush=True)


if __name__ == "__main__":
    main()
