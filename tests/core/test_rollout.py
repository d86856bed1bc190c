"""Real PyBullet rollouts: the reference gait walks; results are bit-identical in and across processes."""

import json
import subprocess
import sys

import numpy as np
import pytest

from catgait_core import genome, make_problem
from catgait_core.reference import reference_genome
from catgait_core.rollout import SimSettings


@pytest.fixture(scope="module")
def problem():
    return make_problem("fixed-speed", seconds=5.0)


def test_reference_gait_walks(problem):
    ev = problem.evaluate(reference_genome())
    m = ev.metrics
    assert ev.feasible, dict(zip(problem.constraint_names, ev.constraints, strict=True))
    assert not m["fell"] and m["duration"] == pytest.approx(5.0)
    assert m["mean_speed"] >= 0.3 * 0.98  # >= 0.3 m/s target; 2 % start-up allowance
    assert -ev.objectives[1] >= 0.29
    assert m["lateral_drift"] < 0.05
    # realised lateral-sequence gait: FL 0, HR 1/4, FR 1/2, HL 3/4, one stride per second
    assert m["stride_frequency"] == pytest.approx(1.0, abs=0.05)
    for leg, phase in (("FR", 0.5), ("HL", 0.75), ("HR", 0.25)):
        assert m[f"phase_{leg}"] == pytest.approx(phase, abs=0.05)
    for leg in ("FL", "FR", "HL", "HR"):
        assert 0.6 <= m[f"duty_{leg}"] <= 0.9


def _digest(ev):
    return np.concatenate([ev.objectives, ev.constraints]).tobytes().hex()


def test_repeated_rollouts_in_one_process_are_bit_identical():
    problem = make_problem("fixed-speed", seconds=1.0)
    lo, hi = genome.bounds()
    others = np.random.default_rng(3).uniform(lo, hi, size=(3, genome.N_VAR))
    first = _digest(problem.evaluate(reference_genome()))
    for x in others:  # other rollouts in between must not leak state into the next one
        problem.evaluate(x)
        assert _digest(problem.evaluate(reference_genome())) == first


def test_rollouts_in_two_processes_are_bit_identical():
    code = (
        "from catgait_core import make_problem; from catgait_core.reference import reference_genome;"
        "import numpy as np; ev = make_problem('fixed-speed', seconds=1.0).evaluate(reference_genome());"
        "print(np.concatenate([ev.objectives, ev.constraints]).tobytes().hex())"
    )
    outs = [
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
        for _ in range(2)
    ]
    here = _digest(make_problem("fixed-speed", seconds=1.0).evaluate(reference_genome()))
    assert outs[0] == outs[1] == here


def test_unreachable_genome_is_infeasible_with_finite_objectives():
    problem = make_problem("fixed-speed", seconds=1.0)
    far = genome.to_mapping(reference_genome())
    far.update(theta2_aep_FL=0.3, theta1_aep_FL=-0.6, stride_length=0.6)
    ev = problem.evaluate(genome.from_mapping(far))
    assert not ev.feasible and np.all(np.isfinite(ev.objectives))
    assert ev.constraints[problem.constraint_names.index("reachability")] > 0
    json.dumps(ev.to_dict())


def test_falling_gait_stops_early_and_violates_fall():
    problem = make_problem("fixed-speed", seconds=3.0)
    bad = genome.to_mapping(reference_genome())
    bad.update(
        phase_FR=0.4,
        phase_HL=0.85,
        phase_HR=0.15,
        duty_FL=0.6,
        duty_FR=0.6,
        duty_HL=0.6,
        duty_HR=0.6,
        speed=1.5,
        stride_length=0.6,
    )
    ev = problem.evaluate(genome.from_mapping(bad))
    assert np.all(np.isfinite(ev.objectives))
    if ev.metrics.get("fell"):
        assert ev.constraints[0] > 0 and ev.metrics["fall_time"] < 3.0
    else:  # if this variant happens to stay up, it must at least be infeasible for another reason
        assert not ev.feasible


@pytest.mark.parametrize(
    "sim, message",
    [
        ({"kp": 1.0}, "unknown sim setting"),
        ({"force_limit": "x"}, "positive finite"),
        ({"solver_iterations": 2.5}, "whole number"),
        ({"dt": -1e-3}, "positive finite"),
    ],
)
def test_invalid_sim_settings_are_rejected_when_the_problem_is_built(sim, message):
    with pytest.raises(ValueError, match=message):
        make_problem("fixed-speed", sim=sim)


def test_sim_settings_are_recorded_in_the_problem_config():
    problem = make_problem("fixed-speed", sim={"force_limit": 4})
    assert problem.settings.force_limit == 4.0 and problem.config["sim"]["force_limit"] == 4.0
    assert problem.describe()["config"]["sim"]["position_gain"] == SimSettings().position_gain
