"""Prometheus metrics of this process's runner, updated where things happen (not counted at scrape).

A scrape must stay O(1) whatever the size of the database: counting the evaluations table of a
thesis-sized job (2 million rows) on every scrape would cost seconds. So the runner counts what it
does as it does it — results stored by status and by worker, evaluation latency per problem,
generation commit time — in a registry of its own (only catgait metrics, no process/GC collectors),
which `/metrics` renders. Each coordinator process is scraped on its own, as Prometheus expects.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from prometheus_client import CollectorRegistry, Counter, Gauge, Histogram, disable_created_metrics, generate_latest

disable_created_metrics()  # one sample per series: `_created` timestamps double the scrape for nothing

REGISTRY = CollectorRegistry(auto_describe=True)

RESULTS = Gauge(
    "catgait_evaluation_results",
    "Evaluation results stored by this process's runner, by status (pending: dispatched, no result yet).",
    ["status"],
    registry=REGISTRY,
)
FAILURES = Counter(
    "catgait_evaluation_failures",
    "Evaluations that failed after the evaluator's retries (stored as infeasible), this process.",
    registry=REGISTRY,
)
RESULTS_BY_WORKER = Counter(
    "catgait_worker_results", "Results stored by this process's runner, by worker.", ["worker"], registry=REGISTRY
)
EVAL_SECONDS = Histogram(
    "catgait_evaluation_seconds",
    "Evaluation (rollout) duration reported by the worker, by problem.",
    ["problem"],
    buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0, 300.0),
    registry=REGISTRY,
)
COMMIT_SECONDS = Histogram(
    "catgait_generation_commit_seconds",
    "Time to commit one generation (survivors, RNG state, archive, retention) in one transaction.",
    buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0),
    registry=REGISTRY,
)
for _status in ("done", "failed", "pending"):
    RESULTS.labels(_status).set(0)


# the labelled series the runner updates per result, looked up once each (a `labels()` call takes a
# lock and builds a key: several per result add up at thousands of results per second)
_STATUS = {status: RESULTS.labels(status) for status in ("done", "failed", "pending")}
_BY_WORKER: dict[str, Any] = {}
_BY_PROBLEM: dict[str, Any] = {}


def set_inflight(n: int) -> None:
    """Evaluations dispatched by this runner and not yet back."""
    _STATUS["pending"].set(n)


def result(*, problem: str, worker: str, failed: bool, duration_s: float | None) -> None:
    """One result handed to the writer (called once per outcome, on the runner thread)."""
    _STATUS["failed" if failed else "done"].inc()
    if failed:
        FAILURES.inc()
    key = worker or "?"
    series = _BY_WORKER.get(key)
    if series is None:
        series = _BY_WORKER[key] = RESULTS_BY_WORKER.labels(key)
    series.inc()
    if duration_s is not None and duration_s > 0:
        hist = _BY_PROBLEM.get(problem)
        if hist is None:
            hist = _BY_PROBLEM[problem] = EVAL_SECONDS.labels(problem)
        hist.observe(duration_s)


@contextmanager
def commit_timer() -> Iterator[None]:
    t = time.perf_counter()
    try:
        yield
    finally:
        COMMIT_SECONDS.observe(time.perf_counter() - t)


def render() -> bytes:
    return generate_latest(REGISTRY)
