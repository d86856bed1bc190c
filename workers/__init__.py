"""Evaluation layer: evaluators behind one seam (serial, process pool, Ray). Never touches the DB."""

import catgait_core  # noqa: F401  (first: pins the floating-point profile before numpy or torch load)
from workers.base import EvalOutcome, EvalTask, Evaluator, EvaluatorUnavailable, ProblemSpec, failed_evaluation
from workers.local import ProcessPoolEvaluator, SerialEvaluator

__all__ = [
    "EvalOutcome",
    "EvalTask",
    "Evaluator",
    "EvaluatorUnavailable",
    "ProblemSpec",
    "ProcessPoolEvaluator",
    "SerialEvaluator",
    "failed_evaluation",
]
