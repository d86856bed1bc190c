"""Build a problem from its name and a JSON-able config: the one place that knows every problem."""

from __future__ import annotations

from typing import Any

from catgait_core.problems.base import Problem

PROBLEM_NAMES: tuple[str, ...] = ("fixed-speed", "cpg-gru", "zdt1", "zdt2", "zdt3")


def make_problem(name: str, **config: Any) -> Problem:
    """Return the problem `name` configured by `config`; ValueError names an unknown problem."""
    if name in ("zdt1", "zdt2", "zdt3"):
        from catgait_core.problems.zdt import ZDTProblem

        return ZDTProblem(name=name, **config)
    if name == "fixed-speed":
        from catgait_core.problems.fixed_speed import FixedSpeedProblem

        return FixedSpeedProblem(**config)
    if name == "cpg-gru":
        from catgait_core.problems.cpg_gru import CpgGruProblem

        return CpgGruProblem(**config)
    raise ValueError(f"unknown problem {name!r}; known problems: {', '.join(PROBLEM_NAMES)}")
