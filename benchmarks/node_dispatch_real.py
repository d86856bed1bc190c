"""Driver CPU per result of the real Ray evaluator: an actor per CPU against node-level dispatch.

A real multi-node Ray cluster on this machine (`ray.cluster_utils.Cluster`: a head with 0 CPUs and
`--nodes` nodes of `--cpus` CPUs each), the real `RayEvaluator` in both modes with its real actors
(per CPU: `EvaluationActor` processes; per node: `NodeActor` and its pool of rollout processes), and a
real problem whose evaluation sleeps (`zdt1` with `eval_delay`), so the rollout costs no CPU and the
driver's share is what is measured: this process's CPU time per result, and the wall time of a batch.

    .venv/bin/python benchmarks/node_dispatch_real.py --nodes 2 --cpus 8 --evaluations 320 --delay 0.2
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time

import numpy as np
import ray

from workers.base import EvalTask, ProblemSpec
from workers.ray_evaluator import RayEvaluator


def measure(ev: RayEvaluator, spec: ProblemSpec, tasks: list[EvalTask]) -> tuple[float, float]:
    """(driver CPU µs per result, wall s) of one batch."""
    cpu, wall = time.process_time(), time.perf_counter()
    n = sum(1 for o in ev.evaluate(spec, tasks) if not o.failed)
    assert n == len(tasks), f"{len(tasks) - n} evaluations failed"
    return (time.process_time() - cpu) / n * 1e6, time.perf_counter() - wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=2)
    ap.add_argument("--cpus", type=int, default=8, help="CPUs declared per node (its actors / pool processes)")
    ap.add_argument("--evaluations", type=int, default=320)
    ap.add_argument("--delay", type=float, default=0.2, help="seconds each evaluation sleeps in its process")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    from ray.cluster_utils import Cluster

    from workers.cluster import connect_ray

    tmp = tempfile.mkdtemp(prefix="nd", dir="/tmp")
    os.makedirs(os.path.join(tmp, "ray"))
    os.environ["RAY_TMPDIR"] = tmp
    node_args = {"temp_dir": tmp, "object_store_memory": 200 * 1024 * 1024, "include_dashboard": False}
    cluster = Cluster(initialize_head=True, head_node_args={**node_args, "num_cpus": 0})
    conn = None
    try:
        for _ in range(args.nodes):
            cluster.add_node(**node_args, num_cpus=args.cpus)
        cluster.wait_for_nodes()
        conn = connect_ray(address=cluster.address, temp_dir=tmp)
        spec = ProblemSpec("zdt1", {"eval_delay": args.delay})
        rng = np.random.default_rng(0)
        tasks = [EvalTask(i, rng.uniform(0.0, 1.0, 30)) for i in range(args.evaluations)]
        evs = {"per_cpu": RayEvaluator(), "per_node": RayEvaluator(node_dispatch=True)}
        for _ in range(args.rounds):
            for name, ev in evs.items():  # each mode holds every CPU: the other's processes are released
                ev.wait_for_workers(timeout_s=300)
                measure(ev, spec, tasks[: 2 * args.nodes * args.cpus])  # builds the problem in every process
                us, wall = measure(ev, spec, tasks)
                ev.release()
                deadline = time.monotonic() + 60
                while ray.available_resources().get("CPU", 0) < args.nodes * args.cpus and time.monotonic() < deadline:
                    time.sleep(0.2)
                print(f"{name}: results={len(tasks)} driver_cpu_us_per_result={us:.0f} wall_s={wall:.2f} "
                      f"load={os.getloadavg()[0]:.1f}", flush=True)
        for ev in evs.values():
            ev.close()
    finally:
        if conn is not None:
            conn.close()
        cluster.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
