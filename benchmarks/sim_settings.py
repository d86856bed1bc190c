"""What each simulation setting does to the torque objective, to the speed ceiling and to rollout cost.

For the default settings and one-at-a-time variants (motor force limit, PD gains, solver iterations,
friction) this prints, side by side:
- Γ_T of the reference walk (5 s) and the share of it that is chatter: 1 - Γ_T of the torque smoothed
  over 20 ms / Γ_T (ringing of the position motors at touchdown is not the gait's cost);
- the reference walk's mean speed (does the motion change?);
- the fastest feasible gait among the speed ladder (the reference walk scaled to 0.25 ... 3.0 m/s,
  `catgait_core.gaits.speed_ladder`) — a hand-set probe of the ceiling, not a search;
- the median CPU time of a full 5 s rollout.

    python benchmarks/sim_settings.py [--workers 2]
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from catgait_core import genome
from catgait_core.gaits import LADDER_SPEEDS, speed_ladder
from catgait_core.problems.fixed_speed import FixedSpeedProblem, plan_from_trajectory
from catgait_core.problems.simulated import sim_settings
from catgait_core.reference import reference_genome
from catgait_core.rollout import Simulator
from catgait_core.trajectory import joint_trajectory

VARIANTS: list[tuple[str, dict]] = [
    ("default", {}),
    ("force 3 N m", {"force_limit": 3.0}),
    ("force 5 N m", {"force_limit": 5.0}),
    ("force 20 N m", {"force_limit": 20.0}),
    ("Kp 0.02", {"position_gain": 0.02}),
    ("Kp 0.1", {"position_gain": 0.1}),
    ("Kp 0.3", {"position_gain": 0.3}),
    ("Kd 0.5", {"velocity_gain": 0.5}),
    ("100 iterations", {"solver_iterations": 100}),
    ("200 iterations", {"solver_iterations": 200}),
    ("friction 0.6", {"ground_friction": 0.6, "toe_friction": 0.6}),
    ("friction 1.5", {"ground_friction": 1.5, "toe_friction": 1.5}),
]


def _smoothed_share(sim: dict) -> tuple[float, float, float]:
    """(Γ_T, chatter share, mean speed) of the reference walk under `sim`."""
    s = sim_settings(sim)
    p = genome.decode(reference_genome())
    trace = Simulator(s).run(plan_from_trajectory(p, joint_trajectory(p, 5.0, s.dt)), record=True)
    tau = trace.torques
    kernel = np.ones(20) / 20
    smooth = np.stack([np.convolve(tau[:, j], kernel, mode="same") for j in range(12)], axis=1)
    full = float((tau**2).sum(axis=1).mean())
    return full, 1.0 - float((smooth**2).sum(axis=1).mean()) / full, float(trace.end_position[0] / 5.0)


_PROBLEMS: dict[str, FixedSpeedProblem] = {}  # per worker process: one PyBullet client per setting


def _ladder_member(args: tuple[dict, np.ndarray]) -> tuple[bool, float, float]:
    sim, x = args
    key = repr(sorted(sim.items()))
    if key not in _PROBLEMS:
        _PROBLEMS[key] = FixedSpeedProblem(sim=sim)
    problem = _PROBLEMS[key]
    t0 = time.process_time()
    ev = problem.evaluate(x)
    return ev.feasible, float(-ev.objectives[1]), time.process_time() - t0


def measure(name: str, sim: dict, pool: ProcessPoolExecutor) -> dict:
    torque, chatter, speed = _smoothed_share(sim)
    ladder = list(pool.map(_ladder_member, [(sim, x) for x in speed_ladder()]))
    feasible = [v for ok, v, _ in ladder if ok]
    full_trials = [t for ok, v, t in ladder if ok] or [t for _, _, t in ladder]
    return {"name": name, "torque": torque, "chatter": chatter, "speed": speed,
            "ceiling": max(feasible) if feasible else float("nan"),
            "feasible": f"{len(feasible)}/{len(LADDER_SPEEDS)}", "cpu": float(np.median(full_trials))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print(f"{'setting':<16} {'ref Γ_T':>8} {'chatter':>8} {'ref m/s':>8} {'ladder max':>10} {'feasible':>9} "
          f"{'CPU s/5 s':>9}")
    with ProcessPoolExecutor(args.workers) as pool:
        for name, sim in VARIANTS:
            r = measure(name, sim, pool)
            print(f"{r['name']:<16} {r['torque']:>8.2f} {r['chatter']:>8.2f} {r['speed']:>8.3f} {r['ceiling']:>10.3f} "
                  f"{r['feasible']:>9} {r['cpu']:>9.2f}", flush=True)


if __name__ == "__main__":
    main()
