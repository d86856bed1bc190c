"""Initialise a CPG+GRU genome from two fixed-speed gaits and check it walks at the anchors and between.

    .venv/bin/python scripts/cpg_anchor_walks.py SLOW.json FAST.json [--epochs N] [--stance-weight W]
        [--between F ...] [--velocity-weight W] [--out GENOME.json]
    .venv/bin/python scripts/cpg_anchor_walks.py SLOW.json FAST.json --genome GENOME.json   # check only

SLOW/FAST are fixed-speed genome files ({"x": [43 values]} or {"variables": {...}}). The fit is
`catgait_core.cpg.init.initialise` with the given settings; the check runs the genome 8 s at each
anchor's constant speed and at the speed midway, and prints per speed: fall, mean speed and Γ_T
against the source gait's fixed-speed rollout (the midway against the interpolated 43-vector's).
The numbers go to docs/cpg.md §7 with the command that produced them.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg import genome as cg
from catgait_core.cpg.init import InitConfig, initialise, source_torques
from catgait_core.cpg.refine import RefineConfig, refine_offsets

SECONDS = 8.0


def load43(path: str) -> np.ndarray:
    data = json.loads(Path(path).read_text())
    if "variables" in data:
        return fixed_genome.from_mapping(data["variables"])
    return np.asarray(data["x"], dtype=np.float64)


def check(x: np.ndarray, period_model: dict, slow43: np.ndarray, fast43: np.ndarray,
          duty_generator: str = "narrow") -> list[dict]:
    """8 s at the two anchors' speeds and midway: the genome against the source (or interpolated) gait."""
    fixed = make_problem("fixed-speed", seconds=SECONDS)
    rows = []
    for name, g43 in (("slow", slow43), ("midway", 0.5 * (slow43 + fast43)), ("fast", fast43)):
        v = float(fixed_genome.decode(g43).speed)
        src = fixed.evaluate(g43)
        problem = make_problem("cpg-gru", speed_start=v, speed_end=v, seconds=SECONDS, period_model=period_model,
                               duty_generator=duty_generator)
        ev = problem.evaluate(x)
        rows.append({
            "at": name, "speed": v, "fell": bool(ev.metrics["fell"]), "fall_time": ev.metrics["fall_time"],
            "feasible": bool(ev.feasible), "mean_speed": float(ev.metrics["mean_speed"]),
            "torque": float(ev.objectives[0]), "source_speed": float(-src.objectives[1]),
            "source_torque": float(src.objectives[0]), "source_feasible": bool(src.feasible),
        })
        r = rows[-1]
        fall = "walks 8 s" if not r["fell"] else f"falls at {r['fall_time']:.2f} s"
        print(f"  {name:6s} v {v:.3f}: {fall:16s} feasible {r['feasible']!s:5s} mean speed {r['mean_speed']:.3f}"
              f" (source {r['source_speed']:.3f}, {100 * (r['mean_speed'] / r['source_speed'] - 1):+.0f} %)"
              f"  Γ_T {r['torque']:.1f} (source {r['source_torque']:.1f}, ×{r['torque'] / r['source_torque']:.2f})",
              flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("slow")
    ap.add_argument("fast")
    ap.add_argument("--genome", help="check this cpg-gru genome file instead of fitting")
    ap.add_argument("--epochs", type=int, default=1000)
    ap.add_argument("--stance-weight", type=float, default=1.0)
    ap.add_argument("--velocity-weight", type=float, default=1e-3)
    ap.add_argument("--learning-rate", type=float, default=3e-2)
    ap.add_argument("--between", type=float, nargs="*", default=[])
    ap.add_argument("--seed", type=int, default=0, help="the fit's seed (the PT-RNN's starting weights)")
    ap.add_argument("--duty-generator", choices=("narrow", "wide"), default="narrow")
    ap.add_argument("--ramp", type=float, nargs=2, help="also fit along this ramp (InitConfig.ramp)")
    ap.add_argument("--blend-rate", type=float, default=20.0)
    ap.add_argument("--out", help="write the fitted genome here")
    ap.add_argument("--refine", type=int, default=0,
                    help="then refine the 12 output offsets with this many ES generations (catgait_core.cpg.refine)")
    ap.add_argument("--refine-candidates", type=int, default=4)
    ap.add_argument("--refine-sigma", type=float, default=1.0, help="initial ES step, degrees")
    ap.add_argument("--refine-seed", type=int, default=0)
    ap.add_argument("--refine-gain", type=float, default=0.0, help="relative step of the per-joint output gains")
    ap.add_argument("--refine-torque-weight", type=float, default=0.0,
                    help="hold each anchor's Γ_T near its source's (RefineConfig.torque_weight; 0: off)")
    ap.add_argument("--refine-torque-tolerance", type=float, default=0.2)
    ap.add_argument("--refine-out", help="write the refined genome here")
    args = ap.parse_args()
    slow43, fast43 = load43(args.slow), load43(args.fast)
    if args.genome:
        data = json.loads(Path(args.genome).read_text())
        x, pm = cg.from_dict(data), data["period_model"]
        dg = cg.duty_generator_of(data)
    else:
        dg = args.duty_generator
        config = InitConfig(max_epochs=args.epochs, time_budget=1e9, stance_weight=args.stance_weight,
                            velocity_weight=args.velocity_weight, learning_rate=args.learning_rate,
                            between=tuple(args.between), seed=args.seed, duty_generator=dg,
                            blend_rate=args.blend_rate, ramp=None if args.ramp is None else tuple(args.ramp))
        t0 = time.process_time()
        result = initialise(slow43, fast43, config)
        x = result.genome
        pm = {"speeds": list(result.period_model.speeds), "periods": list(result.period_model.periods)}
        print(f"fit: {args.epochs} epochs, ℓθ (anchors, trial) {result.loss:.4f}, last epoch (all fitted gaits)"
              f" {result.history[-1][2]:.4f}, {time.process_time() - t0:.0f} CPU-s", flush=True)
        if args.out:
            Path(args.out).write_text(json.dumps({
                **cg.to_dict(x, duty_generator=dg), "period_model": pm,
                "init_config": {"max_epochs": args.epochs, "velocity_weight": args.velocity_weight,
                                "stance_weight": args.stance_weight, "between": list(args.between),
                                "learning_rate": args.learning_rate, "warmup": config.warmup,
                                "seconds": config.seconds, "align_phase": config.align_phase,
                                "anchors": [Path(args.slow).name, Path(args.fast).name]},
                "loss": result.loss}) + "\n")
    check(x, pm, slow43, fast43, dg)
    if args.refine:
        speeds = [float(fixed_genome.decode(g).speed) for g in (slow43, 0.5 * (slow43 + fast43), fast43)]
        t0 = time.process_time()
        targets: tuple[float | None, ...] = ()
        if args.refine_torque_weight > 0:
            slow_t, fast_t = source_torques([slow43, fast43], SECONDS)
            targets = (slow_t, None, fast_t)
        refine = RefineConfig(iterations=args.refine, candidates=args.refine_candidates, sigma_deg=args.refine_sigma,
                              seed=args.refine_seed, gain_sigma=args.refine_gain, torque_targets=targets,
                              torque_weight=args.refine_torque_weight,
                              torque_tolerance=args.refine_torque_tolerance)
        result = refine_offsets(x, pm, speeds, refine, duty_generator=dg)
        print(f"refine: {args.refine} x {args.refine_candidates} candidates, {result.rollouts} rollouts, "
              f"score {result.start_score:.3f} -> {result.score:.3f}, offsets (deg) "
              f"{np.round(np.degrees(result.offsets), 2).tolist()}, {time.process_time() - t0:.0f} CPU-s", flush=True)
        for h in result.history:
            print(f"  generation {h['generation']}: score {h['score']:.3f} sigma {np.degrees(h['sigma']):.3f} deg")
        if args.refine_out:
            Path(args.refine_out).write_text(json.dumps({**cg.to_dict(result.genome, duty_generator=dg),
                                                         "period_model": pm,
                                                         "refine": {"iterations": args.refine,
                                                                    "candidates": args.refine_candidates,
                                                                    "torque_weight": args.refine_torque_weight}})
                                              + "\n")
        check(result.genome, pm, slow43, fast43, dg)


if __name__ == "__main__":
    main()
