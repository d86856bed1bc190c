"""RayEvaluator on a real local cluster (head with 0 CPUs + 2 worker nodes of 1 CPU each).

One cluster serves the whole module: the faults here (a SIGKILLed worker process, timeouts,
failing rollouts) leave the nodes alive; losing a node is tested in test_ray_node_loss.py.
"""

from __future__ import annotations

import os
import signal
import time
from collections import deque
from collections.abc import Iterator

import numpy as np
import pytest
import ray
from sqlalchemy import select

from service.jobs.spec import validate_job
from tests.workers.helpers import (
    FIXED_SPEED,
    LocalCluster,
    assert_identical,
    fixed_speed_batch,
    local_cluster,
    pid_of,
    serial_reference,
)
from workers.base import EvalOutcome, EvalTask, Evaluator, ProblemSpec
from workers.local import SerialEvaluator
from workers.ray_evaluator import RayEvaluator

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def cluster() -> Iterator[LocalCluster]:
    with local_cluster(worker_nodes=2) as c:
        yield c


def zdt_tasks(n: int, seed: int = 0) -> list[EvalTask]:
    rng = np.random.default_rng(seed)
    return [EvalTask(i, rng.uniform(0.0, 1.0, 30)) for i in range(n)]


def serial_by_index(spec: ProblemSpec, tasks: list[EvalTask]) -> dict[int, EvalOutcome]:
    return {o.index: o for o in SerialEvaluator().evaluate(spec, tasks)}


def test_fixed_speed_batch_is_bit_identical_to_serial(cluster: LocalCluster) -> None:
    tasks = fixed_speed_batch()
    reference = serial_reference(FIXED_SPEED, tasks)
    with RayEvaluator() as ev:
        assert isinstance(ev, Evaluator)
        ev.wait_for_workers()  # both running before dispatch: which starts first is not the question here
        outcomes = list(ev.evaluate(FIXED_SPEED, tasks))
        workers = ev.workers()
    assert_identical(outcomes, reference)
    assert all(o.attempts == 1 for o in outcomes)
    # one actor per CPU, one on each worker node, and both got work at dispatch
    assert len(workers) == 2 and len({w["node_id"] for w in workers}) == 2
    assert {pid_of(o) for o in outcomes} == {w["pid"] for w in workers}
    assert sum(o.evaluation.metrics["simulated"] for o in outcomes) >= 8


def test_sigkilled_worker_process_mid_generation_is_replaced_and_results_identical(cluster: LocalCluster) -> None:
    tasks = fixed_speed_batch()
    reference = serial_reference(FIXED_SPEED, tasks)
    with RayEvaluator() as ev:
        before = ev.wait_for_workers()
        stream = ev.evaluate(FIXED_SPEED, tasks)
        first = next(stream)
        victim = next(w["pid"] for w in before if w["pid"] != pid_of(first))
        os.kill(victim, signal.SIGKILL)
        outcomes = [first, *stream]
        after = ev.wait_for_workers()
    assert_identical(outcomes, reference)  # the property: nothing lost, nothing changed
    # while `first` was with us nothing new was dispatched: the victim held exactly `tasks_per_worker`
    # evaluations; those it finished before the kill are kept, of the rest the running one cost an
    # attempt and the queued ones were requeued as they were (how many it finished: a race)
    from_victim = [o for o in outcomes if pid_of(o) == victim]
    redone = [o for o in outcomes if o.attempts == 2]
    assert len(from_victim) + len(redone) <= ev.tasks_per_worker and len(redone) <= 1, (from_victim, redone)
    assert len(redone) == 1 or len(from_victim) == ev.tasks_per_worker  # unfinished: the running one retried
    assert max(o.attempts for o in outcomes) <= 2
    assert victim not in {w["pid"] for w in after} and len(after) == 2  # replaced


def test_failing_rollout_is_quarantined_and_the_rest_of_the_generation_completes(cluster: LocalCluster) -> None:
    # a NaN genome makes Problem.evaluate raise GenomeError inside the worker on every attempt
    spec = ProblemSpec("zdt1", {})
    tasks = zdt_tasks(8)
    bad = EvalTask(3, np.where(np.arange(30) == 5, np.nan, tasks[3].x))
    tasks[3] = bad
    with RayEvaluator(max_attempts=3) as ev:
        outcomes = {o.index: o for o in ev.evaluate(spec, tasks)}
    assert sorted(outcomes) == list(range(8))
    failed = outcomes.pop(3)
    assert failed.failed and failed.attempts == 3
    assert "GenomeError" in failed.error and "x5 is not finite" in failed.error
    assert "after 3 attempt" in failed.error
    assert_identical(list(outcomes.values()), serial_by_index(spec, [t for t in tasks if t.index != 3]))


def test_evaluation_past_its_timeout_kills_the_actor_retries_then_fails(cluster: LocalCluster) -> None:
    slow = ProblemSpec("zdt1", {"eval_delay": 30.0})
    with RayEvaluator(timeout_s=1.0, max_attempts=2) as ev:
        before = {w["pid"] for w in ev.wait_for_workers()}
        outcomes = list(ev.evaluate(slow, zdt_tasks(2)))
        assert sorted(o.index for o in outcomes) == [0, 1]
        for o in outcomes:
            assert o.failed and o.attempts == 2
            assert "timed out after 1 s" in o.error
        # the hung actors were killed and replaced: the same evaluator goes on working (without the
        # 1 s limit, which a fresh actor's first evaluation may exceed on a busy machine)
        ev.timeout_s = None
        spec = ProblemSpec("zdt1", {})
        tasks = zdt_tasks(6, seed=1)
        assert_identical(list(ev.evaluate(spec, tasks)), serial_by_index(spec, tasks))
        after = {w["pid"] for w in ev.wait_for_workers()}  # the second replacement may still be starting
    assert len(after) == 2 and not (after & before)
    for pid in before:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def test_timeout_counts_only_running_time_not_time_queued_behind_other_evaluations(cluster: LocalCluster) -> None:
    # 6 in flight per actor, 0.5 s each: the sixth waits 2.5 s, so 3 s after submission > timeout 2 s,
    # while each one runs 0.5 s (1.5 s of margin for a busy machine)
    spec = ProblemSpec("zdt1", {"eval_delay": 0.5})
    tasks = zdt_tasks(12, seed=2)
    with RayEvaluator(timeout_s=2.0, tasks_per_worker=6) as ev:
        ev.wait_for_workers()
        list(ev.evaluate(spec, zdt_tasks(2, seed=3)))  # build the problem on both actors first
        outcomes = list(ev.evaluate(spec, tasks))
    assert all(o.attempts == 1 for o in outcomes)
    assert_identical(outcomes, serial_by_index(spec, tasks))


def test_consumer_stopping_early_leaves_the_evaluator_usable(cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {"eval_delay": 0.2})
    tasks = zdt_tasks(10, seed=4)
    with RayEvaluator() as ev:
        stream = ev.evaluate(spec, tasks)
        next(stream)
        stream.close()  # what the runner does when it must stop mid-generation
        outcomes = list(ev.evaluate(spec, tasks))
        assert len(ev.workers()) == 2
    assert_identical(outcomes, serial_by_index(spec, tasks))
    assert ray.cluster_resources().get("CPU") == 2


def test_release_gives_the_cluster_cpus_back_and_evaluation_restarts(cluster: LocalCluster) -> None:
    """An idle coordinator must not hold every CPU (a second coordinator on the cluster would starve)."""
    spec = ProblemSpec("zdt1", {})
    tasks = zdt_tasks(6)
    with RayEvaluator() as ev:
        assert len(ev.wait_for_workers()) == 2  # both running (a fast batch may finish before the second starts)
        first = {o.index: o.evaluation.objectives.tobytes() for o in ev.evaluate(spec, tasks)}
        assert len(ev.workers()) == 2
        ev.release()
        assert ev.workers() == []
        deadline = time.monotonic() + 30
        while ray.available_resources().get("CPU", 0) < 2 and time.monotonic() < deadline:
            time.sleep(0.2)
        assert ray.available_resources().get("CPU", 0) == 2  # the actors' CPUs are free again
        again = {o.index: o.evaluation.objectives.tobytes() for o in ev.evaluate(spec, tasks)}
    assert again == first


# ------------------------------------------------------------------ chunked dispatch (chunk_size)


def test_chunked_calls_give_the_serial_results_and_share_the_queue(cluster: LocalCluster) -> None:
    tasks = fixed_speed_batch()
    reference = serial_reference(FIXED_SPEED, tasks)
    with RayEvaluator(chunk_size=4) as ev:
        ev.wait_for_workers()
        outcomes = list(ev.evaluate(FIXED_SPEED, tasks))
        # 9 tasks over 2 actors × 2 calls: chunks of ceil(9 / 4) = 3
        assert ev._chunk(deque(range(9)), 4, ev.chunk_size) == 3
        assert ev._chunk(deque(range(3)), 4, ev.chunk_size) == 1  # a short queue: one per call
    assert_identical(outcomes, reference)
    assert all(o.attempts == 1 for o in outcomes)
    with pytest.raises(ValueError, match="chunk_size"):
        RayEvaluator(chunk_size=0)


def test_chunked_quarantine_charges_only_the_failing_genome(cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {})
    tasks = zdt_tasks(12, seed=5)
    tasks[4] = EvalTask(4, np.where(np.arange(30) == 2, np.nan, tasks[4].x))
    with RayEvaluator(max_attempts=3, chunk_size=3) as ev:
        outcomes = {o.index: o for o in ev.evaluate(spec, tasks)}
    assert sorted(outcomes) == list(range(12))
    failed = outcomes.pop(4)
    assert failed.failed and failed.attempts == 3 and "x2 is not finite" in failed.error
    assert all(o.attempts == 1 for o in outcomes.values())
    assert_identical(list(outcomes.values()), serial_by_index(spec, [t for t in tasks if t.index != 4]))


def test_sigkilled_worker_under_a_chunk_loses_nothing_and_charges_no_attempt(cluster: LocalCluster) -> None:
    spec = ProblemSpec("zdt1", {"eval_delay": 0.3})
    tasks = zdt_tasks(12, seed=6)
    with RayEvaluator(chunk_size=3) as ev:
        before = ev.wait_for_workers()
        list(ev.evaluate(spec, zdt_tasks(2, seed=7)))  # build the problem on both actors first
        stream = ev.evaluate(spec, tasks)
        first = next(stream)  # a whole chunk of 3 came back; every task was dispatched in chunks of 3
        victim = next(w["pid"] for w in before if w["pid"] != pid_of(first))
        os.kill(victim, signal.SIGKILL)
        outcomes = [first, *stream]
        after = ev.wait_for_workers()
    assert_identical(outcomes, serial_by_index(spec, tasks))
    # which evaluation of the chunk killed the actor is unknown, so none of them pays an attempt:
    # they ran again alone (a culprit would then use up its own attempts)
    assert all(o.attempts == 1 for o in outcomes)
    assert victim not in {w["pid"] for w in after} and len(after) == 2


def test_chunked_runner_commits_the_populations_of_the_unchunked_one(  # type: ignore[no-untyped-def]
    cluster: LocalCluster, tmp_path
) -> None:
    """The runner over chunked Ray dispatch: every committed generation equals an uninterrupted
    in-memory run (and so the unchunked evaluator's, which the runner tests hold to the same)."""
    from service.runner.runner import JobRunner
    from service.storage import repository as repo
    from service.storage.arrays import unpack
    from service.storage.engine import get_engine, session_factory
    from service.storage.migrate import upgrade
    from service.storage.models import GenerationRow
    from tests.service.helpers import reference_run

    spec = {"problem": "zdt1", "pop_size": 16, "generations": 4, "seed": 11, "keep_every_k": 1,
            "problem_config": {"n_var": 8}}
    ref = reference_run(spec)
    for chunk in (1, 4):
        url = f"sqlite:///{tmp_path / f'chunk{chunk}.sqlite'}"
        upgrade(url)
        sessions = session_factory(get_engine(url))
        with sessions() as s:
            job_id = repo.create_job(s, job=validate_job(spec)).id
        with RayEvaluator(chunk_size=chunk) as ev:
            res = JobRunner(sessions=sessions, evaluator=ev, lease_seconds=60, heartbeat_seconds=5).run_forever(
                job_id=job_id, once=True)
        assert res and res[0].outcome == "completed"
        with sessions() as s:
            rows = s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id).order_by(GenerationRow.gen))
            rows = list(rows)
            assert [r.gen for r in rows] == [1, 2, 3, 4]
            for r, st in zip(rows, ref, strict=True):
                assert unpack(r.pop_x).tobytes() == st.X.tobytes(), (chunk, r.gen)
                assert unpack(r.pop_f).tobytes() == st.F.tobytes()
                assert unpack(r.pop_rank).tobytes() == st.rank.tobytes()
