"""How much joint-target error a fixed-speed gait survives: for choosing robust anchor pairs.

    .venv/bin/python scripts/cpg_robustness.py [NAME ...] [--rms 0.5 1 2] [--draws 3] [--seconds 8]
        [--extra FILE.json ...] [--out robustness.json]

NAME: gait library entries (`catgait gaits`; default: all). Each gait's joint trajectory goes through
the cpg-gru rollout path (`CpgGruProblem.rollout_targets`: the start state and smoothed velocity
targets the initialised controller gets) at its own constant speed, first as planned, then with a
periodic error added: per joint, random harmonics 1-3 of the gait's cycle scaled to RMS `--rms`
degrees (the PT-RNN's fit error repeats every cycle too). Draws are seeded (`--seed`), so a rerun
prints the same table. `--mode` keeps one part of the error (constant, periodic) or one phase (swing,
stance), to see which error the walk is sensitive to. Per gait and level: how many draws walk the
whole trial, and their mean speed and Γ_T against the unperturbed walk's.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg.init import fixed_speed_gait
from catgait_core.gaits import gait_library

DT = 1e-3


MODES = ("full", "constant", "periodic", "swing", "stance")


def periodic_error(n: int, period: float, rms_deg: float, rng: np.random.Generator, mode: str = "full",
                   stance: np.ndarray | None = None) -> np.ndarray:
    """(n, 12) error, RMS `rms_deg` per joint: random harmonics 1-3 of the cycle plus a constant offset.

    `mode`: "constant" or "periodic" keeps one part; "swing" / "stance" keep the full error only where
    the leg is planned in swing / stance (then it is scaled before masking, so its RMS is lower).
    """
    t = np.arange(n) * DT
    wave = np.zeros((n, 12))
    for h in (1, 2, 3):
        amp = rng.normal(size=(2, 12)) / h
        w = 2 * np.pi * h * t[:, None] / period
        wave += amp[0] * np.sin(w) + amp[1] * np.cos(w)
    offset = np.broadcast_to(rng.normal(size=12) * 0.5, (n, 12))  # a fit leaves a constant offset too
    err = {"constant": offset, "periodic": wave}.get(mode, wave + offset)
    err = err / np.sqrt((err**2).mean(axis=0))
    if mode in ("swing", "stance") and stance is not None:
        keep = np.repeat(stance, 3, axis=1) if mode == "stance" else ~np.repeat(stance, 3, axis=1)
        err = err * keep
    return np.radians(rms_deg) * err


def walk(x43: np.ndarray, seconds: float, error: np.ndarray | None) -> dict:
    p = fixed_genome.decode(x43)
    v = float(p.speed)
    problem = make_problem("cpg-gru", speed_start=v, speed_end=v, seconds=seconds)
    q = fixed_speed_gait(x43, seconds).joints
    if error is not None:
        q = q + error
    ev, trace = problem.rollout_targets(q)
    return {"walks": trace.fall_time is None, "fall_time": trace.fall_time,
            "mean_speed": float(ev.metrics["mean_speed"]), "torque": float(ev.objectives[0]),
            "feasible": bool(ev.feasible)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="*")
    ap.add_argument("--rms", type=float, nargs="*", default=[0.5, 1.0, 2.0], help="error RMS per joint, degrees")
    ap.add_argument("--draws", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--extra", nargs="*", default=[], help="fixed-speed genome files to screen as well")
    ap.add_argument("--mode", choices=MODES, default="full", help="which part of the error to add")
    ap.add_argument("--out")
    args = ap.parse_args()
    gaits = [(g.name, np.asarray(g.x, dtype=np.float64)) for g in gait_library()
             if not args.names or g.name in args.names]
    for path in args.extra:
        gaits.append((Path(path).stem, np.asarray(json.loads(Path(path).read_text())["x"], dtype=np.float64)))
    results = {}
    for name, x43 in gaits:
        p = fixed_genome.decode(x43)
        n = int(round(args.seconds / DT))
        base = walk(x43, args.seconds, None)
        row = {"speed": float(p.speed), "period": float(p.cycle_period), "duty": [float(d) for d in p.duty],
               "planned": base, "levels": {}}
        planned = "walks" if base["walks"] else f"falls at {base['fall_time']:.2f} s"
        print(f"{name:8s} V {p.speed:.3f} T_c {p.cycle_period:.3f} duty {np.round(p.duty, 2)}: as planned {planned}, "
              f"{base['mean_speed']:.3f} m/s, Γ_T {base['torque']:.1f}", flush=True)
        for rms in args.rms:
            rng = np.random.default_rng([args.seed, int(round(rms * 1000))])
            stance = fixed_speed_gait(x43, args.seconds).stance
            draws = [walk(x43, args.seconds, periodic_error(n, p.cycle_period, rms, rng, args.mode, stance))
                     for _ in range(args.draws)]
            row["levels"][str(rms)] = draws
            ok = [d for d in draws if d["walks"]]
            speed = np.mean([d["mean_speed"] / base["mean_speed"] for d in ok]) if ok else float("nan")
            torque = np.mean([d["torque"] / base["torque"] for d in ok]) if ok else float("nan")
            falls = ", ".join(f"{d['fall_time']:.2f}" for d in draws if not d["walks"])
            print(f"    {rms:4.2f}°: walks {len(ok)}/{len(draws)}  speed ×{speed:.2f}  Γ_T ×{torque:.2f}"
                  f"{'  falls at ' + falls + ' s' if falls else ''}", flush=True)
        results[name] = row
    if args.out:
        Path(args.out).write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
