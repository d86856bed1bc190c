"""Rollout speed: our full rollout vs the bare physics limit, side by side in one run.

Full rollout = trajectory generation + motor commands + torque/state readout + fall checks + metrics,
i.e. `FixedSpeedProblem.evaluate` of the reference gait. Bare = the same fresh world (URDF, plane,
PGS solver, motors holding the start pose, four toe contacts) advanced by `stepSimulation` alone.
Runs are interleaved so machine noise hits both alike; medians are reported.

    .venv/bin/python benchmarks/rollout.py [--seconds 5] [--repeats 7]
"""

from __future__ import annotations

import argparse
import statistics
import time

from catgait_core import genome, make_problem
from catgait_core.problems.fixed_speed import plan_from_trajectory
from catgait_core.quiet import pybullet as pb
from catgait_core.reference import reference_genome
from catgait_core.trajectory import joint_trajectory


def bare_steps_per_second(problem, seconds: float) -> float:
    sim = problem.simulator
    p = genome.decode(reference_genome())
    plan = plan_from_trajectory(p, joint_trajectory(p, seconds))
    _, robot = sim._fresh_world(plan)
    c = sim.client
    pb.setJointMotorControlArray(robot, list(range(12)), pb.POSITION_CONTROL, targetPositions=plan.q[0].tolist(),
                                 positionGains=[sim.settings.position_gain] * 12,
                                 velocityGains=[sim.settings.velocity_gain] * 12,
                                 forces=[sim.settings.force_limit] * 12, physicsClientId=c)
    n = plan.q.shape[0]
    t0 = time.perf_counter()
    for _ in range(n):
        pb.stepSimulation(physicsClientId=c)
    return n / (time.perf_counter() - t0)


def full_steps_per_second(problem, x) -> float:
    t0 = time.perf_counter()
    ev = problem.evaluate(x)
    dt = time.perf_counter() - t0
    return ev.metrics["duration"] / problem.settings.dt / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args()
    problem = make_problem("fixed-speed", seconds=args.seconds)
    x = reference_genome()
    full_steps_per_second(problem, x)  # warm-up
    full, bare = [], []
    for _ in range(args.repeats):
        full.append(full_steps_per_second(problem, x))
        bare.append(bare_steps_per_second(problem, args.seconds))
    f, b = statistics.median(full), statistics.median(bare)
    print(f"trial {args.seconds:g} s, {args.repeats} repeats, medians")
    print(f"  bare stepSimulation     {b:9.0f} steps/s")
    print(f"  full catgait rollout    {f:9.0f} steps/s   ({args.seconds * 1000 / f:.3f} s per trial)")
    print(f"  ratio full / bare       {f / b:9.3f}   (goal >= 0.9)")


if __name__ == "__main__":
    main()
