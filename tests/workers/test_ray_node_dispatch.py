"""Node-level dispatch (`RayEvaluator(node_dispatch=True)`) on a real local cluster: a head with 0 CPUs
and 2 worker nodes of 2 CPUs each, so each node actor runs a pool of 2 rollout processes.

The faults: a SIGKILLed rollout process (its evaluation pays one attempt, the pool goes on), a
SIGKILLed node actor (what it held reruns elsewhere, no attempt charged), a NaN genome (quarantined
alone), a rollout past its timeout (its process is killed and replaced)."""

from __future__ import annotations

import os
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import select

from tests.workers.helpers import (
    FIXED_SPEED,
    LocalCluster,
    assert_identical,
    fixed_speed_batch,
    local_cluster,
    pid_of,
    serial_reference,
    wait_until_dead,
)
from workers.base import EvalOutcome, EvalTask, ProblemSpec
from workers.local import SerialEvaluator
from workers.ray_evaluator import RayEvaluator

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    with local_cluster(worker_nodes=2, cpus_per_node=2) as c:
        yield c


def zdt_tasks(n: int, seed: int = 0) -> list[EvalTask]:
    rng = np.random.default_rng(seed)
    return [EvalTask(i, rng.uniform(0.0, 1.0, 30)) for i in range(n)]


def serial_by_index(spec: ProblemSpec, tasks: list[EvalTask]) -> dict[int, EvalOutcome]:
    return {o.index: o for o in SerialEvaluator().evaluate(spec, tasks)}


def test_one_actor_per_node_runs_its_share_on_its_pool_and_equals_serial(cluster: LocalCluster) -> None:
    tasks = fixed_speed_batch()
    reference = serial_reference(FIXED_SPEED, tasks)
    with RayEvaluator(node_dispatch=True) as ev:
        nodes = ev.wait_for_workers()
        outcomes = list(ev.evaluate(FIXED_SPEED, tasks))
    assert_identical(outcomes, reference)
    assert all(o.attempts == 1 for o in outcomes)
    assert len(nodes) == 2 and len({n["node_id"] for n in nodes}) == 2 and all(n["slots"] == 2 for n in nodes)
    pool = {pid for n in nodes for pid in n["pool_pids"]}
    assert len(pool) == 4 and {pid_of(o) for o in outcomes} <= pool
    assert len({pid_of(o) for o in outcomes}) >= 3  # both nodes' pools ran rollouts
    with pytest.raises(ValueError, match="chunk_size"):
        RayEvaluator(node_dispatch=True, chunk_size=2)


def test_first_dispatch_waits_for_starting_node_actors_instead_of_giving_one_node_everything(
        cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {"eval_delay": 0.2})
    tasks = zdt_tasks(16, seed=8)
    with RayEvaluator(node_dispatch=True) as ev:  # no wait_for_workers: the runner does not call it
        outcomes = list(ev.evaluate(spec, tasks))
        nodes = ev.workers()
    assert_identical(outcomes, serial_by_index(spec, tasks))
    by_node = [sum(pid_of(o) in n["pool_pids"] for o in outcomes) for n in nodes]
    assert sorted(by_node) == [8, 8], by_node  # equal slots, equal shares


def test_sigkilled_rollout_process_costs_its_evaluation_one_attempt_and_the_pool_goes_on(
        cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {"eval_delay": 0.4})
    tasks = zdt_tasks(16, seed=1)
    with RayEvaluator(node_dispatch=True) as ev:
        before = ev.wait_for_workers()
        list(ev.evaluate(spec, zdt_tasks(4, seed=2)))  # build the problem in every pool process first
        stream = ev.evaluate(spec, tasks)
        first = next(stream)
        victim = next(p for n in before for p in n["pool_pids"] if p != pid_of(first))
        os.kill(victim, signal.SIGKILL)  # it is running one of the 16 (each process holds 4 of them)
        outcomes = [first, *stream]
        after = ev.wait_for_workers()
    assert_identical(outcomes, serial_by_index(spec, tasks))
    redone = [o for o in outcomes if o.attempts > 1]
    assert len(redone) == 1 and redone[0].attempts == 2, redone  # only the one it was running
    assert sorted(n["pid"] for n in after) == sorted(n["pid"] for n in before)  # the node actors live on
    pools = {p for n in after for p in n["pool_pids"]}
    assert victim not in pools and len(pools) == 4  # replaced in its pool
    wait_until_dead(victim)


def test_sigkilled_node_actor_loses_nothing_charges_nothing_and_is_replaced(cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {"eval_delay": 0.3})
    tasks = zdt_tasks(16, seed=3)
    with RayEvaluator(node_dispatch=True) as ev:
        before = ev.wait_for_workers()
        list(ev.evaluate(spec, zdt_tasks(4, seed=4)))
        stream = ev.evaluate(spec, tasks)
        first = next(stream)
        victim = next(n for n in before if pid_of(first) not in n["pool_pids"])
        os.kill(victim["pid"], signal.SIGKILL)
        outcomes = [first, *stream]
        deadline = time.monotonic() + 60
        while True:  # the replacement on the victim's node may still be starting
            after = ev.wait_for_workers()
            if len(after) == 2 or time.monotonic() > deadline:
                break
            time.sleep(0.2)
    assert_identical(outcomes, serial_by_index(spec, tasks))
    # its rollouts ran in its pool processes, so none of the evaluations it held killed it
    assert all(o.attempts == 1 for o in outcomes)
    assert len(after) == 2 and victim["pid"] not in {n["pid"] for n in after}
    assert {n["node_id"] for n in after} == {n["node_id"] for n in before}
    for pid in victim["pool_pids"]:  # its pool went with it
        wait_until_dead(pid)


def test_failing_genome_is_quarantined_alone(cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {})
    tasks = zdt_tasks(12, seed=5)
    tasks[4] = EvalTask(4, np.where(np.arange(30) == 2, np.nan, tasks[4].x))
    with RayEvaluator(node_dispatch=True, max_attempts=3) as ev:
        outcomes = {o.index: o for o in ev.evaluate(spec, tasks)}
    assert sorted(outcomes) == list(range(12))
    failed = outcomes.pop(4)
    assert failed.failed and failed.attempts == 3 and "x2 is not finite" in failed.error
    assert "after 3 attempt" in failed.error
    assert all(o.attempts == 1 for o in outcomes.values())
    assert_identical(list(outcomes.values()), serial_by_index(spec, [t for t in tasks if t.index != 4]))


def test_rollout_past_its_timeout_is_killed_retried_then_failed(cluster: LocalCluster) -> None:
    with RayEvaluator(node_dispatch=True, timeout_s=1.0, max_attempts=2) as ev:
        before = ev.wait_for_workers()
        outcomes = list(ev.evaluate(ProblemSpec("zdt1", {"eval_delay": 30.0}), zdt_tasks(2)))
        assert sorted(o.index for o in outcomes) == [0, 1]
        for o in outcomes:
            assert o.failed and o.attempts == 2 and "timed out after 1 s" in o.error
        spec = ProblemSpec("zdt1", {})
        tasks = zdt_tasks(6, seed=6)
        ev.timeout_s = None  # a fresh process's first rollout may exceed 1 s on a busy machine
        assert_identical(list(ev.evaluate(spec, tasks)), serial_by_index(spec, tasks))
    hung = {pid_of(o) for o in outcomes}
    assert hung <= {p for n in before for p in n["pool_pids"]}
    for pid in hung:  # the hung processes were killed (the node actors were not)
        wait_until_dead(pid)


def test_consumer_stopping_early_leaves_the_evaluator_usable(cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {"eval_delay": 0.2})
    tasks = zdt_tasks(12, seed=7)
    with RayEvaluator(node_dispatch=True) as ev:
        stream = ev.evaluate(spec, tasks)
        next(stream)
        stream.close()
        outcomes = list(ev.evaluate(spec, tasks))
        assert len(ev.workers()) == 2
    assert_identical(outcomes, serial_by_index(spec, tasks))


def test_runner_over_node_dispatch_commits_the_in_memory_populations(
        cluster: LocalCluster, tmp_path: Path) -> None:
    from service.runner.runner import JobRunner
    from service.storage.arrays import unpack
    from service.storage.migrate import upgrade
    from service.storage.models import GenerationRow
    from tests.service.helpers import create_job_at, reference_run

    spec = {"problem": "zdt1", "pop_size": 16, "generations": 4, "seed": 11, "keep_every_k": 1,
            "problem_config": {"n_var": 8}}
    ref = reference_run(spec)
    url = f"sqlite:///{tmp_path / 'node.sqlite'}"
    upgrade(url)
    sessions, job_id = create_job_at(url, spec)
    with RayEvaluator(node_dispatch=True) as ev:
        res = JobRunner(sessions=sessions, evaluator=ev, lease_seconds=60, heartbeat_seconds=5).run_forever(
            job_id=job_id, once=True)
    assert res and res[0].outcome == "completed"
    with sessions() as s:
        rows = list(s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id).order_by(GenerationRow.gen)))
    assert [r.gen for r in rows] == [1, 2, 3, 4]
    for r, st in zip(rows, ref, strict=True):
        assert unpack(r.pop_x).tobytes() == st.X.tobytes(), r.gen
        assert unpack(r.pop_f).tobytes() == st.F.tobytes()
        assert unpack(r.pop_rank).tobytes() == st.rank.tobytes()


def test_steady_state_runner_over_node_dispatch_equals_the_replay_of_its_record(
        cluster: LocalCluster, tmp_path: Path) -> None:
    """The steady-state runner submits while shares run (several calls per node at once): the committed
    steps equal the in-memory replay of the order in which the results were applied."""
    from service.runner.runner import JobRunner
    from service.runner.steady import replay
    from service.storage.migrate import upgrade
    from tests.service.helpers import create_job_at
    from tests.service.test_runner_steady import _assert_equal_run, _committed, _scorer, _spec, bookkeeping_of

    data = _spec(problem_config={"n_var": 5, "eval_delay": 0.05})
    url = f"sqlite:///{tmp_path / 'steady.sqlite'}"
    upgrade(url)
    sessions, job_id = create_job_at(url, data)
    with RayEvaluator(node_dispatch=True) as ev:
        (res,) = JobRunner(sessions=sessions, evaluator=ev, lease_seconds=60, heartbeat_seconds=5).run_forever(
            job_id=job_id, once=True)
    assert res.outcome == "completed", res.error
    spec, problem, evaluate = _scorer(data)
    rows = _committed(sessions, job_id)
    recorded = [bookkeeping_of(r)[0] for r in rows[1:]]
    keys = [k for a in recorded for k in a]
    assert len(set(keys)) == len(keys), "a result was applied twice"
    _assert_equal_run(rows, replay(spec, problem, evaluate, recorded))
