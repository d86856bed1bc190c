"""What batching the cpg-gru controller saves in the local evaluators, side by side in one run.

A cpg-gru evaluation is the open-loop controller (PG-CPG + PT-RNN over 1 s warm-up + the trial, 9000
sequential steps at 1 kHz) and then the PyBullet rollout. The controller's cost is in its sequential
steps, not in the batch width: a batch of 16 costs ≈ 1.3× one genome alone. This evaluates
the same genomes (copies of a shipped initialised genome, perturbed by `--spread` × the bound width, so
they walk or fall like a real population) through `SerialEvaluator` and a 2-process
`ProcessPoolEvaluator`, one genome per call (`batch_size=1`, what the evaluators did before) and in the
problem's batches, interleaved, and prints medians and the ratios. The results are checked equal.

    .venv/bin/python benchmarks/evaluator_batching.py [--genomes 12] [--repeats 3] [--spread 0.001]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from catgait_core import make_problem
from catgait_core.cpg import anchors
from workers.base import EvalTask, ProblemSpec
from workers.local import ProcessPoolEvaluator, SerialEvaluator

NAME = "init_refined_v0.25_v0.50.json"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--genomes", type=int, default=12)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--spread", type=float, default=0.001, help="perturbation, × bound width")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--speed", type=float, default=None,
                    help="constant target speed, m/s (default: the genome's slow anchor, which it walks)")
    args = ap.parse_args()
    config = anchors.problem_config(NAME)
    args.speed = config["period_model"]["speeds"][0] if args.speed is None else args.speed
    config.update(speed_start=args.speed, speed_end=args.speed, seconds=args.seconds)
    p = make_problem("cpg-gru", **config)
    x = np.asarray(anchors.load(NAME)["x"], dtype=np.float64)
    rng = np.random.default_rng(0)
    X = np.clip(x + args.spread * (p.xu - p.xl) * rng.standard_normal((args.genomes, p.n_var)), p.xl, p.xu)
    spec, tasks = ProblemSpec("cpg-gru", config), [EvalTask(i, g) for i, g in enumerate(X)]
    pools = {b: ProcessPoolEvaluator(processes=2, batch_size=b) for b in (1, None)}
    runs = {
        "serial, one per call": lambda: SerialEvaluator(batch_size=1).evaluate(spec, tasks),
        "serial, batched": lambda: SerialEvaluator().evaluate(spec, tasks),
        "pool of 2, one per call": lambda: pools[1].evaluate(spec, tasks),
        "pool of 2, batched": lambda: pools[None].evaluate(spec, tasks),
    }
    for pool in pools.values():  # start the processes (and their imports) before timing
        list(pool.evaluate(spec, tasks[:2]))
    walls: dict[str, list[float]] = {k: [] for k in runs}
    results: dict[str, list[dict]] = {}
    for _ in range(args.repeats):
        for name, run in runs.items():
            t = time.perf_counter()
            out = sorted(run(), key=lambda o: o.index)
            walls[name].append(time.perf_counter() - t)
            results[name] = [o.evaluation.to_dict() if o.evaluation else {"error": o.error} for o in out]
    for pool in pools.values():
        pool.close()
    first = next(iter(results.values()))
    assert all(r == first for r in results.values()), "batched results differ from one-per-call results"
    fell = sum(bool(r.get("metrics", {}).get("fell")) for r in first)
    print(f"{args.genomes} genomes, {args.seconds:g} s at {args.speed:.4f} m/s, spread {args.spread:g}: {fell} fell; "
          f"load {os.getloadavg()[0]:.1f}; results identical in every mode")
    med = {k: statistics.median(v) for k, v in walls.items()}
    for name, wall in med.items():
        print(f"  {name:26s} median {wall:7.2f} s  ({wall / args.genomes:.3f} s per genome; runs {walls[name]})")
    print(f"  serial: batched / one per call = {med['serial, batched'] / med['serial, one per call']:.3f}")
    print(f"  pool:   batched / one per call = {med['pool of 2, batched'] / med['pool of 2, one per call']:.3f}")


if __name__ == "__main__":
    main()
