"""Optimisation problems: bounds, encode/decode and one-genome evaluation."""

from catgait_core.problems.base import Evaluation, Problem
from catgait_core.problems.registry import PROBLEM_NAMES, make_problem

__all__ = ["Evaluation", "Problem", "PROBLEM_NAMES", "make_problem"]
