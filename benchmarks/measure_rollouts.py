"""Measure what real rollouts cost, and keep it as data for the cluster-scale simulation.

Times real PyBullet rollouts (one process, `nice` recommended) of two genome populations per problem:

- `early`: uniformly random genomes inside the bounds, what generation 1 of a fresh run evaluates
  (mostly early falls, so short rollouts);
- `mid`: the problem's seed genome(s) perturbed by a Gaussian of σ = 0.02 × bound width (many fall
  part-way: a population that is learning to walk);
- `late`: the same with σ = 0.005 × bound width, what a run evaluates once its population walks
  (mostly full-length trials; the thesis's runs spend almost all of their 2000 generations here).

Every record keeps the duration, objectives, constraints and the real metrics dictionary (so the
simulation stores rows of the real size). Output: one JSON file under benchmarks/data/ with the
source of every number (problem, config, genome kind, seed, host load, date).

    nice -n 10 .venv/bin/python benchmarks/measure_rollouts.py --problem fixed-speed --n 120
    nice -n 10 .venv/bin/python benchmarks/measure_rollouts.py --problem cpg-gru --n 40
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from catgait_core.problems.registry import make_problem

DATA = Path(__file__).resolve().parent / "data"


SPREAD = {"mid": 0.02, "late": 0.005}
KINDS = ("early", "mid", "late")


def genomes(problem: Any, kind: str, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` genomes of the given kind (see the module docstring)."""
    xl, xu = np.asarray(problem.xl, float), np.asarray(problem.xu, float)
    if kind == "early":
        return xl + rng.random((n, len(xl))) * (xu - xl)
    seeds = np.asarray(problem.seed_genomes(), float).reshape(-1, len(xl))
    base = seeds[rng.integers(0, len(seeds), n)]
    return np.clip(base + SPREAD[kind] * rng.standard_normal((n, len(xl))) * (xu - xl), xl, xu)


def cpg_config(seconds: float) -> dict[str, Any]:
    """A cpg-gru config around a quickly initialised genome (eq. 17 initialisation, 20 epochs): the
    genome a real cpg-gru job starts from, between the reference walk at 0.6 and 0.9 m/s."""
    from dataclasses import replace

    from catgait_core import genome as fixed_genome
    from catgait_core.cpg import init
    from catgait_core.reference import reference_params

    slow = replace(reference_params(), speed=0.6)
    fast = replace(slow, speed=0.9, stride_length=0.4, duty=np.full(4, 0.7))
    result = init.initialise(fixed_genome.encode(slow), fixed_genome.encode(fast), init.InitConfig(2.0, max_epochs=20))
    return {
        "speed_start": 0.6,
        "speed_end": 0.9,
        "seconds": seconds,
        "period_model": {"speeds": list(result.period_model.speeds), "periods": list(result.period_model.periods)},
        "init_genome": [float(v) for v in result.genome],
    }


def measure(problem_name: str, config: dict[str, Any], n: int, seed: int) -> dict[str, Any]:
    problem = make_problem(problem_name, **config)
    rng = np.random.default_rng(seed)
    problem.evaluate(np.asarray(problem.seed_genomes(), float).reshape(-1, problem.n_var)[0])  # warm client
    records = []
    for kind in KINDS:
        for x in genomes(problem, kind, n, rng):
            t0 = time.perf_counter()
            ev = problem.evaluate(x)
            dt = time.perf_counter() - t0
            d = ev.to_dict()
            records.append({"kind": kind, "duration_s": dt, **d})
    return {
        "source": {
            "what": "wall time of real PyBullet rollouts (problem.evaluate, one process)",
            "problem": problem_name,
            "config": {k: v for k, v in config.items() if k != "init_genome"},
            "n_var": problem.n_var,
            "genomes": {
                "early": "uniform random in bounds",
                **{k: f"seed genome + N(0, {v}·width)" for k, v in SPREAD.items()},
            },
            "seed": seed,
            "host": platform.node(),
            "loadavg_at_end": list(os.getloadavg()),
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "command": f"benchmarks/measure_rollouts.py --problem {problem_name} --n {n} --seed {seed}",
        },
        "records": records,
    }


def summary(data: dict[str, Any]) -> str:
    lines = []
    for kind in KINDS:
        d = np.array([r["duration_s"] for r in data["records"] if r["kind"] == kind])
        if len(d):
            lines.append(
                f"{data['source']['problem']} {kind}: n={len(d)} median={np.median(d):.3f}s "
                f"p10={np.percentile(d, 10):.3f} p90={np.percentile(d, 90):.3f} max={d.max():.3f}"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problem", default="fixed-speed", choices=["fixed-speed", "cpg-gru"])
    ap.add_argument("--n", type=int, default=100, help="rollouts per genome kind")
    ap.add_argument("--seconds", type=float, default=None, help="trial length (default: the problem's)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.problem == "cpg-gru":
        config = cpg_config(8.0 if args.seconds is None else args.seconds)
    else:
        config = {} if args.seconds is None else {"seconds": args.seconds}
    data = measure(args.problem, config, args.n, args.seed)
    out = args.out or DATA / f"rollouts_{args.problem}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(data, separators=(",", ":")))
    print(summary(data))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
