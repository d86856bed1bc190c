"""Measurements behind the fast-anchor initialisation (docs/cpg.md §7.5).

    .venv/bin/python scripts/cpg_ramp_check.py duty-sweep
        duty factor reached by a duty pair per design (b_swing, b_stance, a_pair) over duty skews, at
        equal quarters and the fast gaits' periods 0.13 / 0.21 s; only skews that lock 1:1 at both
    .venv/bin/python scripts/cpg_ramp_check.py calibrate NAME ...
        each library gait's planned duty factors against what `calibrate_gait` reaches with the narrow
        (default) and the wide duty generator
    .venv/bin/python scripts/cpg_ramp_check.py targets SLOW.json FAST.json [--rate 8] [--phase0 0 ...]
        [--mode sigma|linear|joint]
        a phase-continuous ramp trajectory between two fixed-speed gaits, fed straight through the
        cpg-gru rollout path on the 1 -> 2 m/s ramp (no CPG, no PT-RNN): the best an initialised model
        could do. Phase ∫ dt / P(v) from `phase0`; the gait at each step is the 43-vector at fraction
        σ(v) (eq. 16, `--rate`) or (v − v1) / (v2 − v1) (linear), or the σ-blend of the two gaits'
        joint angles (joint)
    .venv/bin/python scripts/cpg_ramp_check.py genome GENOME.json SLOW.json FAST.json
        the genome's ramp target (`catgait_core.cpg.ramp`, the pattern's own phase) through the rollout
        path, the genome's PT-RNN output against it, and the genome itself on the ramp

Profile: `--profile V0:V1:S` (default 1:2:8). Each prints fall time, speed at the fall, RMS tracking
error, lateral drift and target/achieved speed every 0.5 s.
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg import calibration as cal
from catgait_core.cpg import genome as cg
from catgait_core.cpg import pgcpg
from catgait_core.cpg.ramp import joint_angles_at, ramp_speeds, ramp_targets

DT = 1e-3


def load43(path: str) -> np.ndarray:
    return np.asarray(json.loads(Path(path).read_text())["x"], dtype=np.float64)


def summary(ev, trace) -> str:
    tr = ev.metrics["speed_trace"]
    a, t = np.asarray(tr["achieved"]), np.asarray(tr["target"])
    fall = "no fall" if ev.metrics["fall_time"] is None else (
        f"falls {ev.metrics['fall_time']:.2f} s (v {ev.metrics['fall_speed']:.3f})")
    return (f"{fall}, RMS {ev.objectives[1]:.3f} m/s, drift {trace.max_abs_y:.2f} m, Γ_T {ev.objectives[0]:.1f}; "
            + " ".join(f"{t[i]:.2f}/{a[i]:.2f}" for i in range(0, a.size, 5)))


def duty_sweep() -> None:
    deltas = np.linspace(-2.0, 2.0, 21)
    for b_swing, b_stance, a_pair in itertools.product([1.5, 2.5, 3.5, 4.5, 6.0], [1.5, 2.5, 4.0, 6.0],
                                                       [2.0, 2.5, 3.0]):
        design = replace(pgcpg.DEFAULT_DESIGN, b_swing=b_swing, b_stance=b_stance, a_pair=a_pair)
        u = np.zeros((deltas.size, 8))
        u[:, 4:] = deltas[:, None]
        gaits = [cal._gait_of(u, period, design) for period in (0.13, 0.21)]
        ok = gaits[0].locked & gaits[1].locked
        duty = np.nanmean(np.where(ok[:, None], gaits[0].duty, np.nan), axis=1) if ok.any() else None
        span = "none lock" if duty is None else f"{np.nanmin(duty):.2f}-{np.nanmax(duty):.2f}"
        print(f"b_swing {b_swing} b_stance {b_stance} a_pair {a_pair}: duty {span} over {int(ok.sum())} of "
              f"{deltas.size} skews in [-2, 2]", flush=True)


def calibrate(names: list[str]) -> None:
    from catgait_core.gaits import library_gait

    for name in names:
        p = fixed_genome.decode(library_gait(name).x)
        for label, design in pgcpg.DUTY_GENERATORS.items():
            c = cal.calibrate_gait(np.asarray(p.phase), np.asarray(p.duty), p.cycle_period, design)
            print(f"{name} T_c {p.cycle_period:.3f} s, planned duty {np.round(p.duty, 3)}; {label}: duty "
                  f"{np.round(c.achieved_duty, 3)}, phase {np.round(c.achieved_phase, 3)}, "
                  f"{c.iterations} iterations, duty skews {np.round(c.duty_skew, 2)}", flush=True)


def targets(args: argparse.Namespace, profile: tuple[float, float, float]) -> None:
    slow43, fast43 = load43(args.slow), load43(args.fast)
    slow, fast = fixed_genome.decode(slow43), fixed_genome.decode(fast43)
    model = pgcpg.PeriodModel(speeds=(slow.speed, fast.speed), periods=(slow.cycle_period, fast.cycle_period))
    pm = {"speeds": list(model.speeds), "periods": list(model.periods)}
    problem = make_problem("cpg-gru", speed_start=profile[0], speed_end=profile[1], seconds=profile[2],
                           period_model=pm)
    speed = problem.speed_profile()
    if args.mode == "linear":
        f = np.clip((speed - slow.speed) / (fast.speed - slow.speed), 0.0, 1.0)
    else:
        f = pgcpg.blend_weight(speed, 0.5 * (slow.speed + fast.speed), args.rate)
    for phase0 in args.phase0:
        period = model.period(speed)
        phase = phase0 + np.cumsum(DT / period) - DT / period
        if args.mode == "joint":
            frac = np.mod(phase, 1.0)
            q = ((1 - f)[:, None] * joint_angles_at(slow, frac * slow.cycle_period)
                 + f[:, None] * joint_angles_at(fast, frac * fast.cycle_period))
        else:
            # ramp_targets on a synthetic pattern whose stance onsets are the planned touchdowns
            q = ramp_targets(slow43, fast43, _pattern_of_phase(phase, np.asarray(slow.phase)), f)
        ev, trace = problem.rollout_targets(q)
        print(f"{Path(args.slow).stem}/{Path(args.fast).stem} {args.mode} rate {args.rate:g} phase0 {phase0:.3f}: "
              f"{summary(ev, trace)}", flush=True)


def _pattern_of_phase(phase: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """An (n, 8) stand-in pattern whose leg k enters stance at phase offsets[k] (+ whole cycles), half a
    cycle long: all `ramp.pattern_phase` reads of a pattern."""
    out = np.zeros((phase.size, 8))
    for leg in range(4):
        inside = np.mod(phase - offsets[leg], 1.0) < 0.5
        out[:, 2 * leg + 1] = np.where(inside, 1.0, -1.0)
    return out


def genome_check(args: argparse.Namespace, profile: tuple[float, float, float]) -> None:
    data = json.loads(Path(args.genome).read_text())
    x, config = cg.from_dict(data), cg.problem_config_of(data)
    slow43, fast43 = load43(args.slow), load43(args.fast)
    problem = make_problem("cpg-gru", speed_start=profile[0], speed_end=profile[1], seconds=profile[2], **config)
    warm = int(round(problem.config["warmup"] / DT))
    params, _ = cg.decode_batch(x[None])
    speeds = ramp_speeds(profile[0], profile[1], profile[2], problem.config["warmup"])
    trace = pgcpg.generate_pattern(params, speeds[None], problem.period_model, problem.design)
    settle = int(np.ceil(3.0 * float(problem.period_model.period(profile[0])) / DT))
    target = ramp_targets(slow43, fast43, trace.pattern[0], trace.meta["sigma"][0], settle)[warm:]
    ev, tr = problem.rollout_targets(target)
    print(f"ramp target at the pattern's phase: {summary(ev, tr)}")
    q = problem.joint_targets(x[None])[0][0]
    err = np.degrees(q - target)
    per_second = " ".join(f"{np.sqrt(np.mean(err[i:i + 1000] ** 2)):.1f}" for i in range(0, err.shape[0], 1000))
    print(f"PT-RNN output against it: RMS {np.sqrt(np.mean(err ** 2)):.2f}°, max {np.abs(err).max():.1f}°; "
          f"RMS per second {per_second}")
    ev, tr = problem.rollout_targets(q)
    print(f"genome: {summary(ev, tr)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    sub.add_parser("duty-sweep")
    c = sub.add_parser("calibrate")
    c.add_argument("names", nargs="+")
    t = sub.add_parser("targets")
    t.add_argument("slow")
    t.add_argument("fast")
    t.add_argument("--rate", type=float, default=8.0)
    t.add_argument("--phase0", type=float, nargs="*", default=[0.0])
    t.add_argument("--mode", choices=("sigma", "linear", "joint"), default="sigma")
    g = sub.add_parser("genome")
    g.add_argument("genome")
    g.add_argument("slow")
    g.add_argument("fast")
    for p in (t, g):
        p.add_argument("--profile", default="1:2:8")
    args = ap.parse_args()
    if args.what == "duty-sweep":
        duty_sweep()
        return
    if args.what == "calibrate":
        calibrate(args.names)
        return
    v0, v1, seconds = (float(v) for v in args.profile.split(":"))
    if args.what == "targets":
        targets(args, (v0, v1, seconds))
    else:
        genome_check(args, (v0, v1, seconds))


if __name__ == "__main__":
    main()
