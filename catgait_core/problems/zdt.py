"""pymoo's ZDT test problems behind the catgait problem contract, for fast tests and demos."""

from __future__ import annotations

import hashlib
import os
import time
from typing import Any

import numpy as np
from pymoo.problems.multi.zdt import ZDT1, ZDT2, ZDT3

from catgait_core.problems.base import Evaluation, Problem

_ZDT = {"zdt1": ZDT1, "zdt2": ZDT2, "zdt3": ZDT3}


class ZDTProblem(Problem):
    """ZDT1/2/3 with n_var variables (default 30) and no constraints.

    Two config keys exist for tests and demos of the runner (they never change a result):
    `eval_delay` sleeps that many seconds per evaluation (so a run lasts long enough to be killed
    mid-generation), and `eval_log` appends one line `pid time sha1(x)` per evaluation to that file
    (an independent witness of how often each genome was really evaluated).
    """

    objective_names = ("f1", "f2")
    constraint_names = ()

    def __init__(
        self, name: str = "zdt1", n_var: int = 30, eval_delay: float = 0.0, eval_log: str | None = None,
        **config: Any,
    ) -> None:
        if name not in _ZDT:
            raise ValueError(f"unknown ZDT problem {name!r}")
        if int(n_var) < 2:
            raise ValueError(f"n_var must be at least 2, got {n_var}")
        if not float(eval_delay) >= 0.0:
            raise ValueError(f"eval_delay must be >= 0, got {eval_delay}")
        if config:
            raise ValueError(f"unknown config key(s) for {name}: {', '.join(sorted(config))}")
        extra: dict[str, Any] = {}
        if eval_delay:
            extra["eval_delay"] = float(eval_delay)
        if eval_log:
            extra["eval_log"] = str(eval_log)
        super().__init__(n_var=int(n_var), **extra)
        self.name = name
        self.eval_delay = float(eval_delay)
        self.eval_log = eval_log
        self._pymoo = _ZDT[name](n_var=int(n_var))
        self.xl = np.asarray(self._pymoo.xl, dtype=np.float64)
        self.xu = np.asarray(self._pymoo.xu, dtype=np.float64)
        self.var_names = tuple(f"x{i}" for i in range(int(n_var)))

    def _evaluate(self, x: np.ndarray) -> Evaluation:
        if self.eval_delay:
            time.sleep(self.eval_delay)
        f = self._pymoo.evaluate(x[None, :], return_values_of=["F"])
        if self.eval_log:
            line = f"{os.getpid()} {time.time():.6f} {hashlib.sha1(x.tobytes()).hexdigest()[:16]}\n"
            fd = os.open(self.eval_log, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
            try:
                os.write(fd, line.encode())
            finally:
                os.close(fd)
        return Evaluation(objectives=np.asarray(f[0], dtype=np.float64), constraints=np.empty(0))
