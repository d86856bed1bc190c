"""`ask_ahead: 1` when a step's batch applies offspring of the step after it.

The asked-ahead offspring go out as soon as they are stored, so on a cluster the next step's short
rollouts (early falls) come back before this step's long ones and are applied first. A serial
evaluator never does that, so these tests use `LifoEvaluator`: serial, but its stream returns the
task submitted last first — a fixed arrival order unlike submission order. The run must equal the
in-memory replay of the order its commits recorded, and a run stopped after such a commit must
resume to the same (nothing applied twice, no stored result evaluated again)."""

from __future__ import annotations

import hashlib
import threading
from collections.abc import Callable, Iterator, Sequence

import numpy as np
from sqlalchemy import select

from service.jobs.spec import validate_job
from service.runner.runner import JobRunner
from service.runner.steady import asked_ahead, replay
from service.storage import repository as repo
from service.storage.arrays import unpack
from service.storage.models import EvaluationRow, GenerationRow
from tests.service.test_runner_steady import _assert_equal_run, _committed, _scorer, bookkeeping_of, state_of
from workers.base import EvalOutcome, EvalTask, ProblemSpec
from workers.local import SerialEvaluator


class _LifoStream:
    def __init__(self, owner: LifoEvaluator, problem: ProblemSpec) -> None:
        self.owner, self.problem = owner, problem
        self.waiting: list[EvalTask] = []

    def submit(self, tasks: Sequence[EvalTask]) -> None:
        self.waiting.extend(tasks)

    def next(self) -> EvalOutcome:
        task = self.waiting.pop()  # the newest first
        self.owner.evaluated.append(hashlib.sha1(np.ascontiguousarray(task.x).tobytes()).hexdigest())
        (outcome,) = SerialEvaluator().evaluate(self.problem, [task])
        if self.owner.on_result is not None:
            self.owner.on_result(len(self.owner.evaluated))
        return outcome

    def close(self) -> None:
        self.waiting.clear()


class LifoEvaluator:
    """A serial evaluator whose stream returns the task submitted last first."""

    def __init__(self, on_result: Callable[[int], None] | None = None) -> None:
        self.evaluated: list[str] = []  # genome digests, in evaluation order
        self.on_result = on_result

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        return SerialEvaluator().evaluate(problem, tasks)

    def stream(self, problem: ProblemSpec) -> _LifoStream:
        return _LifoStream(self, problem)


DATA = {"problem": "zdt1", "pop_size": 6, "generations": 8, "seed": 17, "steady_batch": 4, "ask_ahead": 1,
        "keep_every_k": 1, "problem_config": {"n_var": 4}}


def _applied(rows: list[GenerationRow]) -> list[list[tuple[int, int]]]:
    return [bookkeeping_of(r)[0] for r in rows[1:]]


def test_batches_apply_the_next_steps_offspring_and_replay(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(DATA)).id
    ev = LifoEvaluator()
    runner = JobRunner(sessions=sessions, evaluator=ev, lease_seconds=5, heartbeat_seconds=0.2)
    (res,) = runner.run_forever(job_id=job_id, once=True)
    assert res.outcome == "completed", res.error
    rows = _committed(sessions, job_id)
    applied = _applied(rows)
    # step k's batch holds offspring of step k + 1 (out before tell k): the case this file is about
    assert any(g == row.gen + 1 for row, batch in zip(rows[1:], applied, strict=True) for g, _ in batch)
    keys = [k for a in applied for k in a]
    assert len(set(keys)) == len(keys), "a result was applied twice"
    assert len(ev.evaluated) == len(set(ev.evaluated))  # each genome evaluated once
    spec, problem, evaluate = _scorer(DATA)
    _assert_equal_run(rows, replay(spec, problem, evaluate, applied))
    # the submission order is another run: the order is what the record is for
    assert unpack(rows[-1].pop_f).tobytes() != replay(spec, problem, evaluate)[-1].F.tobytes()
    # a commit's in-flight keys include the next step's unapplied offspring; `ahead` counts that step
    for row, nxt in zip(rows[1:-1], rows[2:], strict=True):
        _, inflight = bookkeeping_of(row)
        assert asked_ahead(state_of(row)) == nxt.n_offspring
        assert {g for g, _ in inflight} <= set(range(2, row.gen + 2))


def test_stopped_after_such_a_commit_resumes_to_its_replay(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(DATA)).id
    paused = threading.Event()

    def pause_at(n: int) -> None:  # mid-step, once a few steps have applied the next one's offspring
        if n == 21 and not paused.is_set():
            paused.set()
            with sessions() as s:
                repo.set_status(s, job_id=job_id, action="pause")

    ev = LifoEvaluator(pause_at)
    runner = JobRunner(sessions=sessions, evaluator=ev, lease_seconds=5, heartbeat_seconds=0.01)
    (res,) = runner.run_forever(job_id=job_id, once=True)
    assert res.outcome == "paused", res.error
    first = _committed(sessions, job_id)
    assert 3 <= len(first) < DATA["generations"]
    assert any(g == r.gen + 1 for r, batch in zip(first[1:], _applied(first), strict=True) for g, _ in batch)
    with sessions() as s:
        stored = {(g, i) for g, i in s.execute(select(EvaluationRow.gen, EvaluationRow.idx).where(
            EvaluationRow.job_id == job_id, EvaluationRow.status != "pending"))}
        offspring = {g: unpack(x) for g, x in s.execute(select(GenerationRow.gen, GenerationRow.offspring_x).where(
            GenerationRow.job_id == job_id))}
        repo.set_status(s, job_id=job_id, action="resume")
    done_before = {hashlib.sha1(np.ascontiguousarray(offspring[g][i]).tobytes()).hexdigest() for g, i in stored}
    n_before = len(ev.evaluated)
    ev.on_result = None
    (res,) = runner.run_forever(job_id=job_id, once=True)
    assert res.outcome == "completed", res.error
    assert not done_before & set(ev.evaluated[n_before:]), "a stored result was evaluated again"
    rows = _committed(sessions, job_id)
    assert [r.pop_f for r in rows[: len(first)]] == [r.pop_f for r in first]
    keys = [k for a in _applied(rows) for k in a]
    assert len(set(keys)) == len(keys), "a result was applied twice"
    spec, problem, evaluate = _scorer(DATA)
    _assert_equal_run(rows, replay(spec, problem, evaluate, _applied(rows)))
