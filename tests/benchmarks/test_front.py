"""The front benchmark at toy size: each catgait configuration runs through the service's runner with
its own options, and the scoring reads only what was feasible."""

from __future__ import annotations

import numpy as np
import pytest

from tests.benchmarks.loader import load

pytestmark = pytest.mark.timeout(300)


def test_push_configuration_runs_as_a_job_with_the_push_and_scores_its_feasible_front() -> None:
    front = load("benchmarks/front.py")
    r = front.run_catgait("catgait-push", pop=14, generations=2, seconds=0.5, workers=1, seed=3)
    assert r["spec"]["problem_config"] == {"seeds": "ladder", "speed_push": 0.25}
    assert r["n_feasible"] >= 1 and len(r["F"]) >= r["n_feasible"]  # the seeds walk 0.5 s
    s = front.score(r["F"], force_limit=10.0)
    assert s["max_speed"] == pytest.approx(float(np.max(-r["F"][:, 1]))) and 0 < s["hv"] < 1
    assert front.score(np.empty((0, 2)), force_limit=10.0)["hv"] == 0.0


def test_climb_configuration_chains_stage_jobs_and_scores_every_stage() -> None:
    front = load("benchmarks/front.py")
    r = front.run_climb("open:6x2,0.9-1.1:4x2", seconds=0.5, workers=1, seed=3)
    assert r["rollouts"] == 6 * 2 + 4 * 2
    assert [s["window"] for s in r["stages"]] == [(None, None), (0.9, 1.1)]
    assert len(r["F"]) >= r["n_feasible"] >= 1
    assert front.score(r["F"], force_limit=10.0)["max_speed"] >= max(s["fastest_feasible"] for s in r["stages"])
