"""The job spec: everything that determines a run, validated before a job row is written.

A job is a pure function of its spec (problem + config, NSGA-II settings, seed), so the spec is
stored verbatim in the job row and is the only input the runner needs to rebuild the problem and
the algorithm after a crash. Validation errors name the offending field.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from catgait_core.problems.registry import PROBLEM_NAMES, ROLLOUT_PROBLEMS, make_problem
from service.jobs.description import ProblemDescription

DEFAULT_POP_SIZE: dict[str, int] = {"cpg-gru": 1000}  # per-problem default population (else 100)


class JobSpec(BaseModel):
    """One NSGA-II job. Defaults are the thesis's settings (population 100, pc 0.3, pm 0.1, 2000 gens)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    problem: str = Field(description="registered problem name")
    pop_size: int = Field(100, ge=4, le=100_000, description="NSGA-II population size (cpg-gru: 1000)")
    generations: int = Field(2000, ge=1, le=1_000_000, description="generations incl. the initial one")
    seed: int = Field(default_factory=lambda: secrets.randbelow(2**31), ge=0, le=2**63 - 1, description="RNG seed")
    crossover_prob: float = Field(0.3, ge=0.0, le=1.0, description="SBX probability per mating")
    mutation_prob: float = Field(0.1, ge=0.0, le=1.0, description="PM probability per offspring")
    trial_seconds: float | None = Field(None, gt=0.0, le=3600.0, description="rollout length (s)")
    seed_with_reference: bool = Field(False, description="put the problem's seed genomes in gen 1")
    seed_spread: float = Field(
        0.0, ge=0.0, le=1.0,
        description="fill the rest of gen 1 with the seeds plus Gaussian noise of this fraction of each range",
    )
    problem_config: dict[str, Any] = Field(default_factory=dict, description="extra problem config")
    keep_every_k: int = Field(50, ge=1, le=1_000_000, description="keep genomes of every K-th gen")
    archive_size: int | None = Field(None, ge=1, le=100_000, description="Pareto archive cap")
    steady_batch: int | None = Field(
        None, ge=1, le=100_000, description="steady-state mode: results per survival step (None: generational)"
    )
    ask_ahead: int = Field(
        0, ge=0, le=1,
        description="steady-state mode: breed each step's offspring one step early, from the survivors before "
        "the last tell, and dispatch them at once, so the ask runs and the workers stay busy while the "
        "previous step is evaluated (0: off; a different algorithm; up to steady_inflight + the next step "
        "in flight)",
    )
    steady_inflight: int | None = Field(
        None, ge=1, le=1_000_000,
        description="steady-state mode: evaluations kept in flight, topped up after every step (None: pop_size); "
        "more than pop_size keeps more workers than the population busy, with offspring bred from older "
        "survivors (a different algorithm)",
    )

    @model_validator(mode="before")
    @classmethod
    def _problem_default_population(cls, data: Any) -> Any:
        """Population defaults to the thesis's 100, but 1000 for the 2407-parameter cpg-gru genome."""
        if isinstance(data, dict) and "pop_size" not in data:
            data = {**data, "pop_size": DEFAULT_POP_SIZE.get(str(data.get("problem")), 100)}
        return data

    @field_validator("problem")
    @classmethod
    def _known_problem(cls, value: str) -> str:
        if value not in PROBLEM_NAMES:
            raise ValueError(f"unknown problem {value!r}; known: {', '.join(PROBLEM_NAMES)}")
        return value

    @field_validator("crossover_prob", "mutation_prob", "trial_seconds")
    @classmethod
    def _finite(cls, value: float | None) -> float | None:
        if value is not None and not math.isfinite(value):
            raise ValueError("must be finite")
        return value

    @model_validator(mode="after")
    def _problem_builds(self) -> JobSpec:
        if self.trial_seconds is not None and self.problem not in ROLLOUT_PROBLEMS:
            raise ValueError(f"trial_seconds: not used by problem {self.problem!r} (no rollout)")
        if self.seed_spread > 0 and not self.seed_with_reference:
            raise ValueError("seed_spread: needs seed_with_reference")
        if self.steady_batch is not None and self.steady_batch > self.pop_size:
            raise ValueError(f"steady_batch: at most pop_size ({self.pop_size}), got {self.steady_batch}")
        if self.ask_ahead and self.steady_batch is None:
            raise ValueError("ask_ahead: needs steady_batch (steady-state mode)")
        if self.steady_inflight is not None:
            if self.steady_batch is None:
                raise ValueError("steady_inflight: needs steady_batch (steady-state mode)")
            if self.steady_inflight < self.steady_batch:  # a step waits for steady_batch results
                raise ValueError(
                    f"steady_inflight: at least steady_batch ({self.steady_batch}), got {self.steady_inflight}"
                )
        if "seconds" in self.problem_config:  # one spelling; stored jobs were rewritten by migration 0004
            raise ValueError("problem_config.seconds: set the trial length with trial_seconds")
        return self

    def problem_kwargs(self) -> dict[str, Any]:
        """The config the problem is built from (problem_config plus trial_seconds as `seconds`)."""
        config = dict(self.problem_config)
        if self.trial_seconds is not None:
            config["seconds"] = self.trial_seconds
        return config

    @property
    def in_flight(self) -> int:
        """Evaluations a steady-state job keeps in flight (`steady_inflight`, by default `pop_size`)."""
        return self.steady_inflight if self.steady_inflight is not None else self.pop_size

    @property
    def effective_archive_size(self) -> int:
        return self.archive_size if self.archive_size is not None else self.pop_size


class SpecError(ValueError):
    """An invalid job spec; the message names the field."""


def _format(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err.get("loc", ()))
        msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
        parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(parts)


@dataclass(frozen=True)
class ValidJob:
    """A spec that passed every check, and the description of the problem it builds.

    Only `validate_job` makes one, so whoever holds a ValidJob (the API, `create_job`) holds a spec
    whose problem is known to build, without building it again.
    """

    spec: JobSpec
    description: ProblemDescription


def validate_job(data: Mapping[str, Any] | JobSpec) -> ValidJob:
    """Validate a spec completely, building its problem once.

    Raises SpecError whose message starts with the field's name, e.g. `pop_size: Input should be...`.
    """
    if isinstance(data, JobSpec):
        spec = data
    else:
        try:
            spec = JobSpec.model_validate(data)
        except ValidationError as exc:
            raise SpecError(_format(exc)) from None
    try:
        problem = make_problem(spec.problem, **spec.problem_kwargs())
    except ImportError as exc:
        raise SpecError(f"problem: {spec.problem!r} is not available here ({exc})") from None
    except (TypeError, ValueError) as exc:
        raise SpecError(f"problem_config: {exc}") from None
    if spec.seed_with_reference and len(problem.seed_genomes()) == 0:
        raise SpecError(f"seed_with_reference: problem {spec.problem!r} has no seed genomes")
    if len(problem.seed_genomes()) > spec.pop_size and spec.seed_with_reference:
        raise SpecError("seed_with_reference: more seed genomes than pop_size")
    return ValidJob(spec=spec, description=ProblemDescription.model_validate(problem.describe()))
