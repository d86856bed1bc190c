"""An open-ended evaluation stream: submit tasks at any time, take outcomes as they finish.

The generational runner hands an evaluator one batch and drains it; the steady-state runner keeps a
fixed number of evaluations in flight and adds new ones while older ones are still running, which a
batch interface cannot express. `open_stream` gives every evaluator that ability: evaluators with a
native `stream(problem)` (the Ray evaluator) submit at once; any other evaluator is adapted by
`BatchStream`, which evaluates what was submitted in submission order, one batch after another
(with the serial evaluator that is exactly one task at a time, in order).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Sequence
from typing import Protocol

from workers.base import EvalOutcome, EvalTask, Evaluator, ProblemSpec


class EvalStream(Protocol):
    def submit(self, tasks: Sequence[EvalTask]) -> None: ...

    def next(self) -> EvalOutcome:
        """The next finished task (blocks); only valid while something is submitted and unfinished."""
        ...

    def close(self) -> None: ...


class BatchStream:
    """A stream over any batch evaluator: submitted tasks wait until the running batch is drained."""

    def __init__(self, evaluator: Evaluator, problem: ProblemSpec) -> None:
        self.evaluator, self.problem = evaluator, problem
        self._waiting: deque[EvalTask] = deque()
        self._running: Iterator[EvalOutcome] | None = None

    def submit(self, tasks: Sequence[EvalTask]) -> None:
        self._waiting.extend(tasks)

    def next(self) -> EvalOutcome:
        while True:
            if self._running is None:
                if not self._waiting:
                    raise RuntimeError("next() on a stream with nothing submitted")
                batch, self._waiting = list(self._waiting), deque()
                self._running = iter(self.evaluator.evaluate(self.problem, batch))
            try:
                return next(self._running)
            except StopIteration:
                self._running = None

    def close(self) -> None:
        close = getattr(self._running, "close", None)
        if close is not None:
            close()
        self._running = None
        self._waiting.clear()


def open_stream(evaluator: Evaluator, problem: ProblemSpec) -> EvalStream:
    native = getattr(evaluator, "stream", None)
    return native(problem) if native is not None else BatchStream(evaluator, problem)
