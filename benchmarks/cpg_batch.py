"""Open-loop controller cost per genome: PG-CPG pattern + PT-RNN joint targets for a batch.

Measured before this benchmark existed: one whole-sequence GRU call for 8000 steps ≈ 0.14 s; batched over
100 genomes with their own weights ≈ 13 ms per genome; the physics of the same trial ≈ 0.6 s. The goal:
the controller of a batch costs ≤ 5 % of a rollout's physics per genome. This measures, in one run on one core
(interleaved, medians): our batched PT-RNN, nn.GRU on a single genome, the PG-CPG for the batch,
and the physics of one 8 s walking rollout (the reference walk's targets through `cpg-gru`).

    .venv/bin/python benchmarks/cpg_batch.py [--genomes 100] [--steps 8000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from catgait_core import make_problem
from catgait_core.cpg.calibration import calibrate_gait
from catgait_core.cpg.pgcpg import CPGParams, PeriodModel, generate_pattern
from catgait_core.cpg.ptrnn import N_PARAMETERS, PTRNN, WeightInit, batched_forward, torch_threads
from catgait_core.reference import reference_params
from catgait_core.trajectory import joint_trajectory


def cpg_params(n: int, rng: np.random.Generator) -> CPGParams:
    slow = calibrate_gait(np.array([0.5, 0.75, 0.25]), np.full(4, 0.8), period=0.36)
    fast = calibrate_gait(np.array([0.45, 0.70, 0.20]), np.array([0.70, 0.70, 0.72, 0.72]), period=0.26)
    jitter = lambda a: a[None] + rng.uniform(-0.02, 0.02, (n, a.size))  # noqa: E731
    return CPGParams(
        jitter(slow.phase12),
        jitter(slow.duty8),
        jitter(fast.phase12),
        jitter(fast.duty8),
        np.full(n, 1.5),
        np.full(n, 20.0),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--genomes", type=int, default=100)
    parser.add_argument("--steps", type=int, default=8000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    G, L = args.genomes, args.steps
    params = cpg_params(G, rng)
    model = PeriodModel(speeds=(1.15, 1.87), periods=(0.36, 0.26))
    speed = np.linspace(1.0, 2.0, L)
    weights = WeightInit(0).sample()[None] + 0.05 * rng.standard_normal((G, N_PARAMETERS))
    reference = PTRNN()
    timings: dict[str, list[float]] = {
        "pgcpg": [],
        "ptrnn_f32": [],
        "ptrnn_f64": [],
        "nn_gru_single": [],
        "physics_8s": [],
    }
    problem = make_problem(
        "cpg-gru",
        speed_start=0.3,
        speed_end=0.3,
        seconds=L * 1e-3,
        period_model={"speeds": [0.3, 0.5], "periods": [1.0, 0.8]},
    )
    walk = joint_trajectory(reference_params(), L * 1e-3).q
    with torch_threads(1):
        for _ in range(args.repeats):
            t = time.perf_counter()
            trace = generate_pattern(params, speed, model)
            timings["pgcpg"].append(time.perf_counter() - t)
            pattern = trace.pattern
            for key, dtype in (("ptrnn_f32", torch.float32), ("ptrnn_f64", torch.float64)):
                t = time.perf_counter()
                batched_forward(weights, pattern, dtype=dtype)
                timings[key].append(time.perf_counter() - t)
            t = time.perf_counter()
            with torch.no_grad():
                reference(torch.as_tensor(pattern[:1], dtype=torch.float32))
            timings["nn_gru_single"].append(time.perf_counter() - t)
            t = time.perf_counter()
            problem.rollout_targets(walk)
            timings["physics_8s"].append(time.perf_counter() - t)
    print(f"batch {G} genomes x {L} steps, 1 thread, median of {args.repeats}")
    median = {key: statistics.median(values) for key, values in timings.items()}
    for key, total in median.items():
        per = total if key in ("nn_gru_single", "physics_8s") else total / G
        print(f"  {key:15s} total {total:7.3f} s   per genome {1000 * per:8.2f} ms")
    controller = (median["pgcpg"] + median["ptrnn_f32"]) / G
    print(f"  controller (PG-CPG + PT-RNN f32) per genome: {100 * controller / median['physics_8s']:.1f} % of physics")


if __name__ == "__main__":
    main()
