"""Evaluators that run on this machine: serial (in process) and a process pool."""

from __future__ import annotations

import os
import socket
import time
import traceback
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from functools import lru_cache
from typing import Any

from catgait_core.problems.base import Problem
from catgait_core.problems.registry import make_problem, problem_class
from workers.base import EvalOutcome, EvalTask, ProblemSpec, TaskResult


@lru_cache(maxsize=8)
def _cached_problem(name: str, config_key: str) -> Problem:
    import json

    return make_problem(name, **json.loads(config_key))


def problem_from_spec(spec: ProblemSpec) -> Problem:
    """Rebuild (and cache per process) the problem of a spec; problems keep their simulator client."""
    import json

    return _cached_problem(spec.name, json.dumps(spec.config, sort_keys=True))


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def run_task(spec: ProblemSpec, index: int, x: Any) -> TaskResult:
    """Evaluate one task in the current process; never raises (errors come back as text)."""
    t0 = time.perf_counter()
    try:
        ev = problem_from_spec(spec).evaluate(x)
        return TaskResult(index, ev.to_dict(), None, time.perf_counter() - t0, _worker_name())
    except Exception as exc:  # noqa: BLE001 - a failing rollout must never kill the evaluator
        msg = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}"
        return TaskResult(index, None, msg, time.perf_counter() - t0, _worker_name())


def run_tasks(spec: ProblemSpec, items: Sequence[tuple[int, Any]], size: int | None = None) -> Iterator[TaskResult]:
    """Evaluate tasks in order in the current process, each result as soon as it is done, sharing
    what the problem shares across a batch (`Problem.evaluate_many` over slices of its `batch_size`:
    cpg-gru runs one controller per slice). Each result is what `run_task` gives for that task alone;
    a slice's shared work is charged to its first result's duration. Never raises: if a slice fails
    (an invalid genome, a rollout error), its tasks without a result are run one by one, so a bad
    genome fails alone. `size` overrides the problem's batch size (1: one genome at a time)."""
    size = size or batch_size_of(spec)
    for start in range(0, len(items), size):
        part = items[start : start + size]
        done = 0
        if len(part) > 1:
            t0 = time.perf_counter()
            try:
                for ev in problem_from_spec(spec).evaluate_many([x for _, x in part]):
                    result = TaskResult(part[done][0], ev.to_dict(), None, time.perf_counter() - t0, _worker_name())
                    done += 1
                    yield result
                    t0 = time.perf_counter()
            except Exception:  # noqa: BLE001 - isolate the failure below, task by task
                pass
        for index, x in part[done:]:
            yield run_task(spec, index, x)


def run_chunk(spec: ProblemSpec, items: Sequence[tuple[int, Any]], size: int | None = None) -> list[TaskResult]:
    """`run_tasks` as one list: what a pool process returns for a chunk."""
    return list(run_tasks(spec, items, size))


def batch_size_of(spec: ProblemSpec) -> int:
    """How many genomes of this problem are worth evaluating together (1: no shared work); read from
    the class, so a coordinator can chunk work without building the problem."""
    try:
        return max(1, int(problem_class(spec.name).batch_size))
    except ValueError:  # an unknown problem: each task fails alone, with run_task's message
        return 1


class SerialEvaluator:
    """Evaluates tasks one after another in this process (the reference for determinism tests), in
    batches of the problem's `batch_size` (or `batch_size`; 1 = one genome at a time)."""

    def __init__(self, max_attempts: int = 1, batch_size: int | None = None) -> None:
        self.max_attempts = max_attempts
        self.batch_size = batch_size

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        items = [(t.index, t.x) for t in tasks]
        for task, result in zip(tasks, run_tasks(problem, items, self.batch_size), strict=True):
            attempt = 1
            while result.error is not None and attempt < self.max_attempts:
                attempt += 1
                result = run_task(problem, task.index, task.x)
            yield result.outcome(attempt)


class ProcessPoolEvaluator:
    """Evaluates tasks on a local pool of worker processes, yielding results as they finish; a
    batching problem's tasks go in chunks of up to its `batch_size` (or `batch_size`)."""

    def __init__(self, processes: int | None = None, max_attempts: int = 2, batch_size: int | None = None) -> None:
        self.processes = processes or os.cpu_count() or 1
        self.max_attempts = max_attempts
        self.batch_size = batch_size
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing as mp

            self._pool = ProcessPoolExecutor(self.processes, mp_context=mp.get_context("spawn"))
        return self._pool

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        pool = self._executor()
        # chunks share a problem's batch work; two chunks per process at least, so one slow chunk
        # does not leave the other processes idle at the end
        size = max(1, min(self.batch_size or batch_size_of(problem), -(-len(tasks) // (2 * self.processes))))
        pending: dict[Future[list[TaskResult]], tuple[list[EvalTask], int]] = {}
        for start in range(0, len(tasks), size):
            chunk = list(tasks[start : start + size])
            pending[self._submit(pool, problem, chunk)] = (chunk, 1)
        try:
            yield from self._drain(problem, pool, pending)
        finally:  # the consumer stopped early (pause, cancel, lost lease): drop what has not started
            for fut in pending:
                fut.cancel()

    @staticmethod
    def _submit(pool: ProcessPoolExecutor, problem: ProblemSpec, chunk: list[EvalTask]) -> Future[list[TaskResult]]:
        return pool.submit(run_chunk, problem, [(t.index, t.x) for t in chunk])

    def _drain(
        self,
        problem: ProblemSpec,
        pool: ProcessPoolExecutor,
        pending: dict[Future[list[TaskResult]], tuple[list[EvalTask], int]],
    ) -> Iterator[EvalOutcome]:
        while pending:
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for fut in done:
                if fut not in pending:  # resubmitted below after the pool broke
                    continue
                chunk, attempt = pending.pop(fut)
                try:
                    results = fut.result()
                except BrokenProcessPool as exc:  # a pool process died (e.g. SIGKILL): new pool, retry
                    results = [TaskResult(t.index, None, f"worker process died: {exc}", 0.0, "") for t in chunk]
                    self.close()
                    pool = self._executor()
                    survivors = list(pending.values())
                    pending.clear()  # in place: the caller's dict is what gets cancelled on close
                    pending.update({self._submit(pool, problem, c): (c, a) for c, a in survivors})
                for task, result in zip(chunk, results, strict=True):
                    if result.error is not None and attempt < self.max_attempts:  # retried alone
                        pending[self._submit(pool, problem, [task])] = ([task], attempt + 1)
                    else:
                        yield result.outcome(attempt)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
