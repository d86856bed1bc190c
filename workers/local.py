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
from catgait_core.problems.registry import make_problem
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


class SerialEvaluator:
    """Evaluates tasks one after another in this process (the reference for determinism tests)."""

    def __init__(self, max_attempts: int = 1) -> None:
        self.max_attempts = max_attempts

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        for task in tasks:
            for attempt in range(1, self.max_attempts + 1):
                result = run_task(problem, task.index, task.x)
                if result.error is None or attempt == self.max_attempts:
                    yield result.outcome(attempt)
                    break


class ProcessPoolEvaluator:
    """Evaluates tasks on a local pool of worker processes, yielding results as they finish."""

    def __init__(self, processes: int | None = None, max_attempts: int = 2) -> None:
        self.processes = processes or os.cpu_count() or 1
        self.max_attempts = max_attempts
        self._pool: ProcessPoolExecutor | None = None

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            import multiprocessing as mp

            self._pool = ProcessPoolExecutor(self.processes, mp_context=mp.get_context("spawn"))
        return self._pool

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        pool = self._executor()
        pending: dict[Future[TaskResult], tuple[EvalTask, int]] = {
            pool.submit(run_task, problem, t.index, t.x): (t, 1) for t in tasks
        }
        try:
            yield from self._drain(problem, pool, pending)
        finally:  # the consumer stopped early (pause, cancel, lost lease): drop what has not started
            for fut in pending:
                fut.cancel()

    def _drain(
        self, problem: ProblemSpec, pool: ProcessPoolExecutor, pending: dict[Future[TaskResult], tuple[EvalTask, int]]
    ) -> Iterator[EvalOutcome]:
        while pending:
            done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
            for fut in done:
                if fut not in pending:  # resubmitted below after the pool broke
                    continue
                task, attempt = pending.pop(fut)
                try:
                    result = fut.result()
                except BrokenProcessPool as exc:  # a pool process died (e.g. SIGKILL): new pool, retry
                    result = TaskResult(task.index, None, f"worker process died: {exc}", 0.0, "")
                    self.close()
                    pool = self._executor()
                    survivors = list(pending.values())
                    pending.clear()  # in place: the caller's dict is what gets cancelled on close
                    pending.update({pool.submit(run_task, problem, t.index, t.x): (t, a) for t, a in survivors})
                if result.error is not None and attempt < self.max_attempts:
                    pending[pool.submit(run_task, problem, task.index, task.x)] = (task, attempt + 1)
                else:
                    yield result.outcome(attempt)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
