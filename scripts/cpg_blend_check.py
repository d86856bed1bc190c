"""How well a CPG+GRU genome reproduces the gaits at and between its anchors, without physics.

    .venv/bin/python scripts/cpg_blend_check.py [GENOME.json] [--fractions 0 0.25 0.5 0.75 1]
        [--anchors SLOW.json FAST.json]

For each fraction f the target is the fixed-speed gait whose 43-vector is (1 − f) slow + f fast (the
shipped anchors, `catgait_core.cpg.anchors`), at its own constant speed; the genome's PG-CPG runs at
that speed (its A(t) blend of the two calibrated gaits), the pattern's touchdown lag behind the gait is
measured and removed as in the initialisation, and the PT-RNN's output over the 8 s trial after the
1 s warm-up is compared with the target: ℓθ (eq. 17 for one gait), joint RMS and max error, and the
pattern's duty factors and lag. Without a file it checks the shipped initialised genome.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core.cpg import anchors
from catgait_core.cpg import genome as cg
from catgait_core.cpg.init import fixed_speed_gait, pattern_lag
from catgait_core.cpg.matsuoka import DT
from catgait_core.cpg.pgcpg import PeriodModel, design_named, generate_pattern
from catgait_core.cpg.ptrnn import batched_forward

WARMUP, SECONDS = 1.0, 8.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("genome", nargs="?")
    ap.add_argument("--fractions", type=float, nargs="*", default=[0.0, 0.25, 0.5, 0.75, 1.0])
    ap.add_argument("--anchors", nargs=2, metavar=("SLOW.json", "FAST.json"),
                    help="the genome's two fixed-speed source files (default: the shipped anchors)")
    args = ap.parse_args()
    if args.genome:
        data = json.loads(Path(args.genome).read_text())
        x, pm = cg.from_dict(data), data["period_model"]
        design = design_named(cg.duty_generator_of(data))
    else:
        x, pm = anchors.initialised()
        design = design_named("narrow")
    slow43, fast43 = anchors.anchor_gaits()
    if args.anchors:
        slow43, fast43 = (np.asarray(json.loads(Path(p).read_text())["x"], dtype=np.float64) for p in args.anchors)
    model = PeriodModel(speeds=tuple(pm["speeds"]), periods=tuple(pm["periods"]))
    params, weights = cg.decode_batch(x[None])
    n = int(round((WARMUP + SECONDS) / DT))
    warm = int(round(WARMUP / DT))
    for f in args.fractions:
        g43 = (1.0 - f) * slow43 + f * fast43
        v = float(fixed_genome.decode(g43).speed)
        trace = generate_pattern(params, np.full((1, n), v), model, design)
        pattern = trace.pattern
        gait = fixed_speed_gait(g43, n * DT)
        lag = pattern_lag(pattern[0], gait, 4 * gait.period)
        target = fixed_speed_gait(g43, n * DT, lag).joints[warm:]
        q = batched_forward(weights, pattern).double().numpy()[0, warm:]
        err = q - target
        stance = pattern[0, warm:, 1::2] > pattern[0, warm:, 0::2]
        duty = stance.mean(axis=0)
        print(f"f {f:.2f} v {v:.3f} m/s: ℓθ {np.mean(np.sum(err ** 2, axis=1)):.4f} rad², joint RMS "
              f"{np.degrees(np.sqrt(np.mean(err ** 2))):.2f}° max {np.degrees(np.abs(err).max()):.1f}°; pattern "
              f"duty {np.round(duty, 2)} (gait {np.round(fixed_genome.decode(g43).duty, 2)}), lag {lag:.3f}",
              flush=True)


if __name__ == "__main__":
    main()
