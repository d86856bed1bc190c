"""Job specs: thesis defaults, and invalid specs rejected with a message naming the field."""

from __future__ import annotations

import pytest

from catgait_core.problems.registry import make_problem
from service.jobs.spec import SpecError, validate_job

BASE = {"problem": "zdt1", "problem_config": {"n_var": 5}}


def test_defaults_are_the_thesis_settings() -> None:
    spec = validate_job({"problem": "zdt2"}).spec
    assert (spec.pop_size, spec.generations, spec.crossover_prob, spec.mutation_prob) == (100, 2000, 0.3, 0.1)
    assert isinstance(spec.seed, int) and spec.seed_with_reference is False


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"pop_size": 2}, "pop_size"),
        ({"pop_size": "many"}, "pop_size"),
        ({"generations": 0}, "generations"),
        ({"seed": -1}, "seed"),
        ({"crossover_prob": 1.5}, "crossover_prob"),
        ({"mutation_prob": -0.1}, "mutation_prob"),
        ({"mutation_prob": float("nan")}, "mutation_prob"),
        ({"problem": "zdt9"}, "problem"),
        ({"trial_seconds": 5.0}, "trial_seconds"),  # zdt has no rollout
        ({"problem_config": {"n_var": 1}}, "problem_config"),
        ({"problem_config": {"bogus": 1}}, "problem_config"),
        ({"seed_with_reference": True}, "seed_with_reference"),  # zdt has no seed genomes
        ({"keep_every_k": 0}, "keep_every_k"),
        ({"popsize": 10}, "popsize"),  # unknown fields are refused, not ignored
    ],
)
def test_invalid_spec_names_the_field(change: dict, field: str) -> None:
    with pytest.raises(SpecError) as info:
        validate_job({**BASE, **change})
    assert str(info.value).startswith(f"{field}:"), str(info.value)


def test_problem_is_required() -> None:
    with pytest.raises(SpecError, match=r"^problem: Field required"):
        validate_job({"pop_size": 10})


def test_fixed_speed_trial_seconds_becomes_problem_seconds() -> None:
    pytest.importorskip("catgait_core.problems.fixed_speed")
    spec = validate_job({"problem": "fixed-speed", "trial_seconds": 2.0, "seed_with_reference": True}).spec
    assert spec.problem_kwargs()["seconds"] == 2.0


def test_trial_length_has_one_spelling() -> None:
    with pytest.raises(SpecError, match=r"^problem_config.seconds: set the trial length with trial_seconds"):
        validate_job({"problem": "fixed-speed", "problem_config": {"seconds": 2.0}})


def test_validation_builds_the_problem_once_and_describes_it() -> None:
    """The description a job records is the built problem's own, with the trial length in its config."""
    job = validate_job({"problem": "fixed-speed", "trial_seconds": 1.5})
    problem = make_problem("fixed-speed", **job.spec.problem_kwargs())
    assert job.description.stored() == problem.describe()
    assert job.description.config["seconds"] == 1.5 and job.description.n_var == problem.n_var


def test_population_defaults_per_problem():
    assert validate_job({"problem": "fixed-speed"}).spec.pop_size == 100
    assert validate_job({"problem": "cpg-gru"}).spec.pop_size == 1000  # the 2407-parameter run (thesis §3.2.3)
    assert validate_job({"problem": "cpg-gru", "pop_size": 8}).spec.pop_size == 8
