"""Evaluation layer: evaluators behind one seam (serial, process pool, Ray). Never touches the DB."""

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
