"""Build a problem from its name and a JSON-able config: the one place that knows every problem."""

from __future__ import annotations

from typing import Any

from catgait_core.problems.base import Problem

PROBLEM_NAMES: tuple[str, ...] = ("fixed-speed", "cpg-gru", "zdt1", "zdt2", "zdt3")
# the problems built as a RolloutProblem (a timed PyBullet trial: they take a job's trial_seconds);
# named here so a spec can be checked without importing a simulator or PyTorch
ROLLOUT_PROBLEMS: tuple[str, ...] = ("fixed-speed", "cpg-gru")


def problem_class(name: str) -> type[Problem]:
    """The class problem `name` is built from (imported on demand: cpg-gru imports PyTorch)."""
    if name in ("zdt1", "zdt2", "zdt3"):
        from catgait_core.problems.zdt import ZDTProblem

        return ZDTProblem
    if name == "fixed-speed":
        from catgait_core.problems.fixed_speed import FixedSpeedProblem

        return FixedSpeedProblem
    if name == "cpg-gru":
        from catgait_core.problems.cpg_gru import CpgGruProblem

        return CpgGruProblem
    raise ValueError(f"unknown problem {name!r}; known problems: {', '.join(PROBLEM_NAMES)}")


def make_problem(name: str, **config: Any) -> Problem:
    """Return the problem `name` configured by `config`; ValueError names an unknown problem."""
    cls = problem_class(name)
    return cls(name=name, **config) if name.startswith("zdt") else cls(**config)
