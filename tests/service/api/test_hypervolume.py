"""The hypervolume reference points and normalisation documented in service/jobs/convergence.py
(re-exported by service/api/hypervolume.py)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from catgait_core.problems.registry import make_problem
from service.api import hypervolume as hv
from service.jobs.description import ProblemDescription


def _described(name: str, **config: Any) -> ProblemDescription:
    return ProblemDescription.model_validate(make_problem(name, **config).describe())

def test_zdt1_true_front_fills_the_documented_fraction_of_the_box() -> None:
    ref = hv.static_reference("zdt1", _described("zdt1"))
    f1 = np.linspace(0, 1, 20001)
    F = np.column_stack([f1, 1 - np.sqrt(f1)])
    # box (0,0)-(1.1,11) minus the area under the front f2 = 1 - sqrt(f1) on [0, 1]
    expected = (1.1 * 11 - 1 / 3) / (1.1 * 11)
    assert math.isclose(hv.hypervolume(F, np.zeros(len(F)), ref), expected, rel_tol=1e-4)


def test_only_feasible_points_inside_the_reference_count() -> None:
    ref = hv.HVReference(np.array([0.0, 0.0]), np.array([1.0, 1.0]), "test")
    F = np.array([[0.5, 0.5], [0.1, 0.1], [2.0, 0.0]])
    assert hv.hypervolume(F[:1], np.zeros(1), ref) == 0.25
    assert hv.hypervolume(F, np.array([0.0, 0.3, 0.0]), ref) == 0.25  # the infeasible one is ignored
    assert hv.hypervolume(F[2:], np.zeros(1), ref) == 0.0  # beyond r in f1
    assert hv.hypervolume(F, np.ones(3), ref) == 0.0


def test_fixed_speed_reference_comes_from_force_limit_and_speed_bound() -> None:
    d = make_problem("fixed-speed").describe()
    ref = hv.static_reference("fixed-speed", ProblemDescription.model_validate(d))
    assert ref.ideal.tolist() == [0.0, -3.5] and ref.reference.tolist() == [12 * 10.0**2, 0.0]
    d["config"]["sim"]["force_limit"] = 2.0
    assert hv.static_reference("fixed-speed", ProblemDescription.model_validate(d)).reference[0] == 48.0
    # a walk of torque ~9.75 at 0.3 m/s alone: (1 - 9.75/1200) * (0.3/3.5)
    value = hv.hypervolume(np.array([[9.75, -0.3]]), np.array([0.0]), ref)
    assert math.isclose(value, (1 - 9.75 / 1200) * 0.3 / 3.5, rel_tol=1e-12)
    # a job pinned to a speed window takes the window's upper bound as its ideal speed
    pinned = hv.static_reference("fixed-speed", _described("fixed-speed", speed_max=1.2))
    assert pinned.ideal.tolist() == [0.0, -1.2]


def test_first_generation_rule_and_cache() -> None:
    assert hv.static_reference("cpg-gru", ProblemDescription()) is None
    F = np.array([[1.0, 5.0], [3.0, 5.0], [9.0, 0.0]])
    ref = hv.reference_from_population(F, np.array([0.0, 0.0, 1.0]))
    assert ref.ideal.tolist() == [1.0, 5.0] and ref.reference.tolist() == [3.2, 6.0]
    assert hv.reference_from_population(F, np.ones(3)) is None
    cache = hv.LRUCache(maxsize=2)
    calls: list[int] = []
    for key in (1, 2, 1, 3, 2):
        cache.get_or_compute(key, lambda k=key: calls.append(k) or k)
    assert calls == [1, 2, 3, 2] and len(cache) == 2  # 2 was evicted by 3, recomputed
