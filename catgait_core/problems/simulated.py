"""What every rollout problem shares: simulation settings and one PyBullet client per process.

The client is created on first use and never pickled, so a problem can be sent to a worker process
(Ray actor, pool process) and builds its own client there, which it then keeps between rollouts.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from catgait_core.problems.base import Problem
from catgait_core.rollout import SimSettings, Simulator


def sim_settings(overrides: dict[str, Any] | None) -> SimSettings:
    """SimSettings with `overrides` applied; ValueError names an unknown or invalid setting."""
    overrides = dict(overrides or {})
    base = SimSettings()
    known = set(base.to_dict())
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown sim setting(s): {', '.join(unknown)}; known: {', '.join(sorted(known))}")
    for key, value in overrides.items():
        default = getattr(base, key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise ValueError(f"sim.{key} must be a positive finite number, got {value!r}")
        if isinstance(default, int) and float(value) != int(value):
            raise ValueError(f"sim.{key} must be a whole number, got {value!r}")
        overrides[key] = type(default)(value)
    return replace(base, **overrides)


class SimulatedProblem(Problem):
    """A problem evaluated by PyBullet rollouts under frozen `settings`."""

    settings: SimSettings
    _sim: Simulator | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_sim"] = None  # the PyBullet client stays in its process
        return state

    @property
    def simulator(self) -> Simulator:
        if self._sim is None:
            self._sim = Simulator(self.settings)
        return self._sim
