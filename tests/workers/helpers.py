"""Shared pieces of the Ray tests: a real local cluster, a fixed-speed batch and its serial reference."""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
import ray
from ray.cluster_utils import Cluster

from catgait_core import genome
from catgait_core.reference import reference_genome
from workers.base import EvalOutcome, EvalTask, ProblemSpec
from workers.cluster import connect_ray
from workers.local import SerialEvaluator

# Short trials keep the module fast while every genome but the two random ones really walks in PyBullet.
FIXED_SPEED = ProblemSpec("fixed-speed", {"seconds": 1.5})

# Fast node-death detection: the defaults take ~15-30 s to declare a killed raylet dead.
FAST_HEALTH_CHECKS = {
    "health_check_initial_delay_ms": 0,
    "health_check_period_ms": 500,
    "health_check_timeout_ms": 500,
    "health_check_failure_threshold": 3,
}


def fixed_speed_batch(n_perturbed: int = 7, n_random: int = 2, seed: int = 4) -> list[EvalTask]:
    """The reference walk, perturbations of it (simulated, many fall) and uniform genomes (mostly IK-rejected)."""
    xl, xu = genome.bounds()
    rng = np.random.default_rng(seed)
    ref = reference_genome()
    xs = [ref]
    xs += [np.clip(ref + 0.05 * (xu - xl) * rng.standard_normal(ref.size), xl, xu) for _ in range(n_perturbed)]
    xs += [rng.uniform(xl, xu) for _ in range(n_random)]
    return [EvalTask(i, x) for i, x in enumerate(xs)]


@lru_cache(maxsize=4)
def _serial(spec_name: str, config_items: tuple, genomes: tuple[bytes, ...]) -> dict[int, EvalOutcome]:
    spec = ProblemSpec(spec_name, dict(config_items))
    tasks = [EvalTask(i, np.frombuffer(b, dtype=np.float64)) for i, b in enumerate(genomes)]
    return {o.index: o for o in SerialEvaluator().evaluate(spec, tasks)}


def serial_reference(spec: ProblemSpec, tasks: Sequence[EvalTask]) -> dict[int, EvalOutcome]:
    """SerialEvaluator's outcomes of a batch (cached, so the modules share one serial run)."""
    assert [t.index for t in tasks] == list(range(len(tasks)))
    return _serial(spec.name, tuple(sorted(spec.config.items())), tuple(np.asarray(t.x).tobytes() for t in tasks))


def assert_identical(outcomes: Sequence[EvalOutcome], reference: dict[int, EvalOutcome]) -> None:
    """Exactly one outcome per task, and objectives/constraints equal to the reference bit for bit."""
    indices = sorted(o.index for o in outcomes)
    assert indices == sorted(reference), f"outcomes for {indices}, expected {sorted(reference)}"
    for o in outcomes:
        ref = reference[o.index]
        assert o.error is None and ref.error is None, (o.error, ref.error)
        assert o.evaluation.objectives.tobytes() == ref.evaluation.objectives.tobytes(), o.index
        assert o.evaluation.constraints.tobytes() == ref.evaluation.constraints.tobytes(), o.index


def wait_until_dead(pid: int, timeout_s: float = 20.0) -> None:
    """Wait for a process to be gone (a removed node's workers may outlive its raylet by a moment)."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        assert time.monotonic() < deadline, f"process {pid} is still alive after {timeout_s:g} s"
        time.sleep(0.1)


def pid_of(outcome: EvalOutcome) -> int:
    return int(outcome.worker.rsplit(":", 1)[1])


@dataclass
class LocalCluster:
    """A `ray.cluster_utils.Cluster` and the private temp dir all its nodes use."""

    cluster: Cluster
    temp_dir: str

    def node_args(self) -> dict[str, Any]:
        return {"temp_dir": self.temp_dir, "object_store_memory": 80 * 1024 * 1024, "include_dashboard": False}

    def add_worker_node(self, num_cpus: int = 1) -> Any:
        return self.cluster.add_node(**self.node_args(), num_cpus=num_cpus)

    def worker_node(self, node_id: str) -> Any:
        return next(n for n in self.cluster.worker_nodes if n.node_id == node_id)


@contextlib.contextmanager
def local_cluster(worker_nodes: int = 2, system_config: dict[str, Any] | None = None,
                  cpus_per_node: int = 1) -> Iterator[LocalCluster]:
    """A real Ray cluster on this machine: a head with 0 CPUs and `worker_nodes` nodes of `cpus_per_node`
    CPUs each.

    All of Ray's files stay in a short private temp dir (unix socket paths must fit ~107 chars), and
    this process is connected to the cluster as its driver.
    """
    tmp = tempfile.mkdtemp(prefix="rt", dir="/tmp")
    saved = os.environ.get("RAY_TMPDIR")
    os.makedirs(os.path.join(tmp, "ray"))
    os.environ["RAY_TMPDIR"] = tmp  # Cluster writes its address file to $RAY_TMPDIR/ray/, not /tmp/ray/
    cluster = None
    conn = None
    try:
        head_args = {"num_cpus": 0, "_system_config": system_config or {}}
        cluster = Cluster(initialize_head=True, head_node_args={**LocalCluster(None, tmp).node_args(), **head_args})
        local = LocalCluster(cluster, tmp)
        for _ in range(worker_nodes):
            local.add_worker_node(cpus_per_node)
        cluster.wait_for_nodes()
        conn = connect_ray(address=cluster.address, temp_dir=tmp)
        assert ray.cluster_resources().get("CPU", 0) == worker_nodes * cpus_per_node
        yield local
    finally:
        if conn is not None:
            conn.close()
        if cluster is not None:
            cluster.shutdown()
        if saved is None:
            os.environ.pop("RAY_TMPDIR", None)
        else:
            os.environ["RAY_TMPDIR"] = saved
        shutil.rmtree(tmp, ignore_errors=True)
