"""pymoo's ZDT test problems behind the catgait problem contract, for fast tests and demos."""

from __future__ import annotations

from typing import Any

import numpy as np
from pymoo.problems.multi.zdt import ZDT1, ZDT2, ZDT3

from catgait_core.problems.base import Evaluation, Problem

_ZDT = {"zdt1": ZDT1, "zdt2": ZDT2, "zdt3": ZDT3}


class ZDTProblem(Problem):
    """ZDT1/2/3 with n_var variables (default 30) and no constraints."""

    objective_names = ("f1", "f2")
    constraint_names = ()

    def __init__(self, name: str = "zdt1", n_var: int = 30, **config: Any) -> None:
        if name not in _ZDT:
            raise ValueError(f"unknown ZDT problem {name!r}")
        super().__init__(n_var=int(n_var), **config)
        self.name = name
        self._pymoo = _ZDT[name](n_var=int(n_var))
        self.xl = np.asarray(self._pymoo.xl, dtype=np.float64)
        self.xu = np.asarray(self._pymoo.xu, dtype=np.float64)
        self.var_names = tuple(f"x{i}" for i in range(int(n_var)))

    def _evaluate(self, x: np.ndarray) -> Evaluation:
        f = self._pymoo.evaluate(x[None, :], return_values_of=["F"])
        return Evaluation(objectives=np.asarray(f[0], dtype=np.float64), constraints=np.empty(0))
