"""The evaluator seam: the one interface the job runner uses to get genomes evaluated.

The runner hands over a problem spec (name + JSON-able config, so any process can rebuild the
problem) and a batch of (index, genome) tasks, and iterates over outcomes *as they complete*, in any
order, so it can store each result at once. Every task yields exactly one outcome: either an
evaluation, or an error after the evaluator's bounded retries (the runner records that individual as
failed and infeasible). Implementations: `SerialEvaluator`, `ProcessPoolEvaluator` (workers.local)
and `RayEvaluator` (workers.ray_evaluator). Evaluators never touch the database.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from catgait_core.problems.base import Evaluation


@dataclass(frozen=True)
class ProblemSpec:
    """What a worker needs to rebuild a problem: its registry name and config."""

    name: str
    config: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class EvalTask:
    index: int
    x: np.ndarray


@dataclass(frozen=True)
class EvalOutcome:
    """One finished task. `evaluation` is None exactly when `error` is set."""

    index: int
    evaluation: Evaluation | None
    error: str | None = None
    attempts: int = 1
    duration_s: float = 0.0
    worker: str = ""

    @property
    def failed(self) -> bool:
        return self.evaluation is None


@dataclass(frozen=True)
class TaskResult:
    """What one evaluation attempt sends back from the process that ran it: plain data (the
    evaluation as `Evaluation.to_dict()`), so it crosses process pools and Ray unchanged."""

    index: int
    evaluation: dict[str, Any] | None  # None exactly when `error` is set
    error: str | None
    duration_s: float
    worker: str

    def outcome(self, attempts: int, error: str | None = None) -> EvalOutcome:
        """The runner's view of this attempt (`error` replaces the attempt's own message)."""
        return EvalOutcome(
            index=self.index,
            evaluation=Evaluation.from_dict(self.evaluation) if self.evaluation is not None else None,
            error=self.error if error is None else error,
            attempts=attempts,
            duration_s=self.duration_s,
            worker=self.worker,
        )


class EvaluatorUnavailable(RuntimeError):
    """The evaluator cannot evaluate anything right now (e.g. no worker can start): the job is not at
    fault, so the runner puts it back in the queue instead of failing it."""


@runtime_checkable
class Evaluator(Protocol):
    """Evaluate a batch; yield one outcome per task as each completes.

    An evaluator may also have `release()` (give idle workers back; the runner calls it when it has no
    job) and `close()` (for good); both are optional, so the seam stays one method."""

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]: ...


def failed_evaluation(problem_n_obj: int, problem_n_constr: int) -> Evaluation:
    """The stand-in result for an individual whose evaluation failed: finite, maximally bad, infeasible.

    Objectives are large but finite (NSGA-II sorting needs finite numbers); every constraint is
    violated, so constraint domination ranks it below every feasible individual.
    """
    return Evaluation(
        objectives=np.full(problem_n_obj, 1e12),
        constraints=np.full(problem_n_constr, 1e12),
        metrics={"failed": True},
    )
