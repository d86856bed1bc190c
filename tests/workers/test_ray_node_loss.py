"""Losing a whole Ray node mid-generation, and the pool following the cluster when a node joins.

Its own cluster, because the fault destroys a node. The head's health checks are shortened so the
killed node is declared dead in ~2 s instead of Ray's default ~15-30 s.
"""

from __future__ import annotations

import time

import pytest
import ray

from tests.workers.helpers import (
    FAST_HEALTH_CHECKS,
    FIXED_SPEED,
    assert_identical,
    fixed_speed_batch,
    local_cluster,
    pid_of,
    serial_reference,
    wait_until_dead,
)
from workers.ray_evaluator import RayEvaluator

pytestmark = pytest.mark.timeout(180)


def _wait_for_cpus(n: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while ray.cluster_resources().get("CPU", 0) != n:
        assert time.monotonic() < deadline, f"cluster CPUs stayed {ray.cluster_resources().get('CPU')}, not {n}"
        time.sleep(0.2)


def _wait_for_pool_without(ev: RayEvaluator, node_id: str, size: int, timeout_s: float = 60.0) -> list[dict]:
    """The evaluator's workers once there are `size` of them and none on `node_id` (or at the timeout):
    an actor of a dead node may be listed until the pool notices it is gone, so wait instead of racing it."""
    deadline = time.monotonic() + timeout_s
    while True:
        now = ev.wait_for_workers()
        if len(now) == size and node_id not in {w["node_id"] for w in now} or time.monotonic() > deadline:
            return now
        time.sleep(0.5)


def test_node_lost_mid_generation_work_is_redone_on_the_remaining_node_then_pool_regrows() -> None:
    tasks = fixed_speed_batch()
    reference = serial_reference(FIXED_SPEED, tasks)
    with local_cluster(worker_nodes=2, system_config=FAST_HEALTH_CHECKS) as cluster, RayEvaluator() as ev:
        workers = ev.wait_for_workers()
        assert len({w["node_id"] for w in workers}) == 2
        stream = ev.evaluate(FIXED_SPEED, tasks)
        first = next(stream)
        victim = next(w for w in workers if w["pid"] != pid_of(first))
        survivor = next(w for w in workers if w is not victim)
        # SIGKILL the node's raylet, object store and worker processes
        cluster.cluster.remove_node(cluster.worker_node(victim["node_id"]), allow_graceful=False)
        rest = list(stream)
        outcomes = [first, *rest]
        assert_identical(outcomes, reference)  # the property: nothing lost, nothing changed
        wait_until_dead(victim["pid"])
        # What the victim finished before its node went is kept; of what it still held, only the running
        # evaluation cost an attempt (queued ones were requeued as they were); the survivor did the rest.
        # How much the victim finished in time is a race (the stream keeps refilling workers while it
        # buffers results), and not asserted.
        from_victim = [o for o in outcomes if pid_of(o) == victim["pid"]]
        redone = [o for o in outcomes if o.attempts == 2]
        assert len(redone) <= 1, redone
        assert all(pid_of(o) == survivor["pid"] for o in outcomes if o not in from_victim)
        assert max(o.attempts for o in outcomes) <= 2

        _wait_for_cpus(1)
        cluster.add_worker_node()
        _wait_for_cpus(2)
        # the pool grows back to one actor per CPU, on live nodes only
        now = _wait_for_pool_without(ev, victim["node_id"], size=2)
        assert len(now) == 2 and len({w["node_id"] for w in now}) == 2
        assert victim["node_id"] not in {w["node_id"] for w in now}
        again = list(ev.evaluate(FIXED_SPEED, tasks))
        assert_identical(again, reference)
        # both actors were running when the batch was dispatched, so both got work
        assert {pid_of(o) for o in again} == {w["pid"] for w in now}


def test_node_lost_under_node_dispatch_its_share_reruns_on_the_other_node_uncharged() -> None:
    """A node with its node actor and pool gone mid-generation: everything it held reruns on the node left,
    no attempt charged (none of its evaluations is to blame); a node that joins gets a node actor."""
    tasks = fixed_speed_batch()
    reference = serial_reference(FIXED_SPEED, tasks)
    with local_cluster(worker_nodes=2, system_config=FAST_HEALTH_CHECKS) as cluster, \
            RayEvaluator(node_dispatch=True) as ev:
        nodes = ev.wait_for_workers()
        assert len({n["node_id"] for n in nodes}) == 2
        stream = ev.evaluate(FIXED_SPEED, tasks)
        first = next(stream)
        victim = next(n for n in nodes if pid_of(first) not in n["pool_pids"])
        cluster.cluster.remove_node(cluster.worker_node(victim["node_id"]), allow_graceful=False)
        outcomes = [first, *stream]
        assert_identical(outcomes, reference)
        assert all(o.attempts == 1 for o in outcomes)
        for pid in [victim["pid"], *victim["pool_pids"]]:
            wait_until_dead(pid)
        _wait_for_cpus(1)
        cluster.add_worker_node()
        _wait_for_cpus(2)
        now = _wait_for_pool_without(ev, victim["node_id"], size=2)
        assert len(now) == 2 and victim["node_id"] not in {n["node_id"] for n in now}
        assert_identical(list(ev.evaluate(FIXED_SPEED, tasks)), reference)
