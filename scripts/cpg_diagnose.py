"""Why an initialised CPG + GRU genome falls: the measurements behind docs/cpg.md §7.

    .venv/bin/python scripts/cpg_diagnose.py CPG.json SLOW.json FAST.json [--sim KEY=VALUE ...]

CPG.json is an `init-cpg` output (its period model is used); SLOW/FAST are its two fixed-speed source
gaits. At each anchor speed (8 s, constant) it prints one line per experiment:

  source, fixed-speed rollout     the gait as the fixed-speed problem simulates it
  source through cpg-gru path     the same joint trajectory through `CpgGruProblem.rollout_targets`
                                  (start state built by `initial_plan`, smoothed velocity targets)
  gru q + gru qd                  the genome as `cpg-gru` evaluates it
  true q + gru qd / gru q + true qd   one of the two PD inputs replaced by the source's
  gru q, qd = 0                   position targets only

and the network's joint-target errors: in the first 20 ms and in steady state, RMS and max.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from catgait_core import genome as fixed_genome
from catgait_core import make_problem
from catgait_core.cpg import genome as cg
from catgait_core.cpg.init import fixed_speed_gait, pattern_lag
from catgait_core.cpg.pgcpg import design_named, generate_pattern
from catgait_core.problems.cpg_gru import initial_plan, velocity_targets


def load43(path: str) -> np.ndarray:
    data = json.loads(Path(path).read_text())
    if "variables" in data:
        return fixed_genome.from_mapping(data["variables"])
    return np.asarray(data["x"], dtype=np.float64)


def line(name: str, trace) -> str:
    steps = trace.steps
    mean_speed = (trace.end_position[0] - trace.start_position[0]) / (steps * trace.dt)
    fall = "walks 8 s" if trace.fall_time is None else f"falls at {trace.fall_time:.3f} s ({trace.fall_reason})"
    return (f"  {name:32s} {fall:40s} mean speed {mean_speed:6.3f} m/s  Γ_T {trace.torque_sq_sum / steps:7.2f}"
            f"  saturated {trace.saturated_fraction:.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cpg")
    ap.add_argument("slow")
    ap.add_argument("fast")
    ap.add_argument("--sim", nargs="*", default=[], help="simulation overrides, e.g. force_limit=10")
    ap.add_argument("--warmup", type=float, default=1.0)
    args = ap.parse_args()
    sim = {k: float(v) for k, v in (s.split("=") for s in args.sim)}
    data = json.loads(Path(args.cpg).read_text())
    x = cg.validate(np.asarray(data["x"], dtype=np.float64))
    pm = data["period_model"]
    dg = cg.duty_generator_of(data)
    seconds = 8.0
    for path in (args.slow, args.fast):
        g43 = load43(path)
        p43 = fixed_genome.decode(g43)
        v = float(p43.speed)
        print(f"{Path(path).name}: V = {v:.3f} m/s, T_c = {p43.cycle_period:.3f} s, duty {np.round(p43.duty, 2)}")
        fixed = make_problem("fixed-speed", seconds=seconds, sim=sim)
        print(line("source, fixed-speed rollout", fixed.rollout(g43)[1]))
        problem = make_problem("cpg-gru", speed_start=v, speed_end=v, seconds=seconds, period_model=pm, sim=sim,
                               warmup=args.warmup, duty_generator=dg)
        warm = int(round(args.warmup / 1e-3))
        q = problem.joint_targets(x[None])[0][0]
        params = cg.decode_batch(x[None])[0]
        speeds = np.full(warm + q.shape[0], v)
        from catgait_core.cpg.pgcpg import PeriodModel

        model = PeriodModel(speeds=tuple(pm["speeds"]), periods=tuple(pm["periods"]))
        pattern = generate_pattern(params, speeds, model, design_named(dg)).pattern[0]
        gait = fixed_speed_gait(g43, (warm + q.shape[0]) * 1e-3)
        lag = pattern_lag(pattern, gait, min(4 * gait.period, 0.5 * speeds.size * 1e-3))
        truth = fixed_speed_gait(g43, (warm + q.shape[0]) * 1e-3, lag).joints[warm:]
        qd_true = np.gradient(truth, 1e-3, axis=0)
        qd_gru = velocity_targets(q, 1e-3, problem.config["velocity_window"])
        print(line("source through cpg-gru path", problem.rollout_targets(truth)[1]))
        for name, qq, qd in (("gru q + gru qd", q, qd_gru), ("true q + gru qd", truth, qd_gru),
                             ("gru q + true qd", q, qd_true), ("gru q, qd = 0", q, 0 * qd_true)):
            print(line(name, problem.simulator.run(initial_plan(qq, qd, v))))
        err = q - truth
        steady = err[int(round(2 * gait.period / 1e-3)):]
        print(f"  pattern lag behind the gait {lag:.3f} cycles; joint error first 20 ms max "
              f"{np.degrees(np.abs(err[:20]).max()):.1f}°, steady RMS {np.degrees(np.sqrt((steady ** 2).mean())):.2f}° "
              f"max {np.degrees(np.abs(steady).max()):.1f}°; velocity error steady RMS "
              f"{np.sqrt(((qd_gru - qd_true)[steady.shape[0] - err.shape[0]:] ** 2).mean()):.2f} rad/s")


if __name__ == "__main__":
    main()
