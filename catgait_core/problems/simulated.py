"""The rollout contract: what every problem evaluated by a PyBullet trial shares and promises.

A `RolloutProblem` has frozen simulation settings, a trial length `seconds`, one PyBullet client per
process and `rollout(x, record=..., render_every=...)`, which returns the evaluation together with
the trace it was scored from (the dashboard's plots and replays re-run exactly that). The fall,
lateral-drift and motor-limit constraints are scored here, once, for every such problem.

The client is created on first use and never pickled, so a problem can be sent to a worker process
(Ray actor, pool process) and builds its own client there, which it then keeps between rollouts.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import replace
from typing import Any

import numpy as np

from catgait_core.problems.base import Evaluation, Problem
from catgait_core.rollout import RolloutTrace, SimSettings, Simulator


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


class RolloutProblem(Problem, ABC):
    """A problem evaluated by PyBullet rollouts of `seconds` under frozen `settings`."""

    settings: SimSettings
    seconds: float  # the trial length (the job spec's trial_seconds)
    _sim: Simulator | None = None

    @abstractmethod
    def rollout(
        self, x: np.ndarray, *, record: bool = False, render_every: int = 0
    ) -> tuple[Evaluation, RolloutTrace | None]:
        """Evaluate a (validated) genome and return the trace it was scored from; None when the genome
        was scored without simulating it (e.g. an unreachable trajectory). `record` keeps per-step
        data for plots, `render_every` > 0 renders a frame every that many physics steps."""

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_sim"] = None  # the PyBullet client stays in its process
        return state

    @property
    def simulator(self) -> Simulator:
        if self._sim is None:
            self._sim = Simulator(self.settings)
        return self._sim


def fall_constraint(trace: RolloutTrace, seconds: float) -> float:
    """> 0 when the rover fell: the fraction of the trial it did not finish (at least 1e-6); else the
    (negative) margin to the nearest fall threshold."""
    if trace.fall_time is None:
        return min(trace.fall_margin, 0.0)
    t_actual = trace.steps * trace.dt
    return max((seconds - t_actual) / seconds, 1e-6)


def limit_constraints(
    trace: RolloutTrace, *, max_saturated_fraction: float, joint_speed_limit: float | None
) -> list[float]:
    """The motor-limit constraints: time at the force limit, and the peak joint speed if limited."""
    g = [trace.saturated_fraction - max_saturated_fraction]
    if joint_speed_limit is not None:
        g.append(trace.peak_joint_speed - float(joint_speed_limit))
    return g
