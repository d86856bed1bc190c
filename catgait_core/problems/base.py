"""The problem contract every optimisation problem of catgait follows.

A problem is built from a plain JSON-able config (so a worker on another machine can rebuild it from
the job spec), has box bounds, and evaluates *one* genome at a time into objectives (minimised),
constraints (pymoo convention: feasible when every value is <= 0) and free-form metrics. Evaluation
must be a pure function of (config, genome): bit-identical in any process, any number of times, alone
or in a batch (`evaluate_many`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence, Sized
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np


@dataclass(frozen=True)
class Evaluation:
    """What one rollout (or test-function call) returns."""

    objectives: np.ndarray  # shape (n_obj,), float64, minimised
    constraints: np.ndarray  # shape (n_constr,), float64, feasible when <= 0
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def feasible(self) -> bool:
        return bool(np.all(self.constraints <= 0.0))

    def to_dict(self) -> dict[str, Any]:
        return {
            "objectives": [float(v) for v in self.objectives],
            "constraints": [float(v) for v in self.constraints],
            "metrics": jsonable(self.metrics),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Evaluation:
        return cls(
            objectives=np.asarray(data["objectives"], dtype=np.float64),
            constraints=np.asarray(data["constraints"], dtype=np.float64),
            metrics=dict(data.get("metrics") or {}),
        )


def jsonable(value: Any) -> Any:
    """Turn numpy scalars/arrays into plain Python; non-finite floats into None (JSON has no NaN).

    The coordinator converts every result's metrics (a cpg-gru result holds a speed trace of
    hundreds of floats), so plain floats and lists of them take a short path to the same output."""
    kind = type(value)
    if kind is float:
        return value if math.isfinite(value) else None
    if kind is list and set(map(type, value)) == {float}:
        if math.isfinite(sum(value)):  # no NaN or infinity among them (C loops, not a Python one)
            return value[:]
        return [v if math.isfinite(v) else None for v in value]
    if kind is str or kind is bool or kind is int or value is None:
        return value
    if kind is dict:  # a metrics dictionary: mostly plain scalars, converted in place of a call each
        out: dict[str, Any] = {}
        for k, v in value.items():
            vk = type(v)
            if vk is float:
                out[str(k)] = v if math.isfinite(v) else None
            elif vk is str or vk is int or vk is bool or v is None:
                out[str(k)] = v
            else:
                out[str(k)] = jsonable(v)
        return out
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return [jsonable(v) for v in value.tolist()]
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


class GenomeError(ValueError):
    """A genome that cannot be evaluated: wrong shape, non-finite or out of bounds."""


class Sizes:
    """Numbers of variables, objectives and constraints, read from the bounds and the names: a problem
    and the description recorded of it answer them alike."""

    if TYPE_CHECKING:  # declared for the type checker only: pydantic must not take them for fields
        xl: Sized
        objective_names: Sized
        constraint_names: Sized

    @property
    def n_var(self) -> int:
        return len(self.xl)

    @property
    def n_obj(self) -> int:
        return len(self.objective_names)

    @property
    def n_constr(self) -> int:
        return len(self.constraint_names)


class Problem(Sizes):
    """Base class: subclasses set the attributes below and implement `_evaluate`."""

    name: str = ""
    var_names: tuple[str, ...] = ()
    objective_names: tuple[str, ...] = ()
    constraint_names: tuple[str, ...] = ()
    xl: np.ndarray
    xu: np.ndarray
    # how many genomes an evaluator should hand `evaluate_many` at once: 1 for problems whose
    # evaluations share nothing; more where a batch shares work (cpg-gru: one controller run)
    batch_size: int = 1

    def __init__(self, **config: Any) -> None:
        self.config: dict[str, Any] = dict(config)

    def check_genome(self, x: Any) -> np.ndarray:
        """Return x as a float64 vector or raise GenomeError naming what is wrong."""
        try:
            arr = np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise GenomeError(f"genome is not a vector of numbers: {exc}") from None
        if arr.ndim != 1 or arr.shape[0] != self.n_var:
            raise GenomeError(f"genome must have {self.n_var} values, got shape {arr.shape}")
        bad = ~np.isfinite(arr)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise GenomeError(f"genome value {self._var(i)} is not finite ({arr[i]})")
        tol = 1e-9 * np.maximum(1.0, np.abs(self.xu - self.xl))
        out = (arr < self.xl - tol) | (arr > self.xu + tol)
        if out.any():
            i = int(np.flatnonzero(out)[0])
            raise GenomeError(
                f"genome value {self._var(i)}={float(arr[i])!r} is outside its bounds "
                f"[{float(self.xl[i])}, {float(self.xu[i])}]"
            )
        return arr

    def _var(self, i: int) -> str:
        return self.var_names[i] if i < len(self.var_names) else f"x[{i}]"

    def evaluate(self, x: Any) -> Evaluation:
        """Evaluate one genome (validated first)."""
        return self._evaluate(self.check_genome(x))

    def evaluate_many(self, X: Sequence[Any]) -> Iterator[Evaluation]:
        """Evaluate genomes in order, yielding each one's result as soon as it is done. Each result
        equals `evaluate` of that genome alone, bit for bit; a problem whose evaluations share work
        overrides this (and raises before yielding anything if any genome is invalid)."""
        for x in X:
            yield self.evaluate(x)

    def _evaluate(self, x: np.ndarray) -> Evaluation:  # pragma: no cover - abstract
        raise NotImplementedError

    def seed_genomes(self) -> np.ndarray:
        """Genomes to put into the initial population when a job asks for seeding (may be empty)."""
        return np.empty((0, self.n_var))

    def repair(self, X: np.ndarray) -> np.ndarray:
        """Map offspring (n, n_var) into the part of the box worth simulating; identity by default.

        Must be a pure function of X: the optimiser applies it before storing offspring, and a
        resumed run must repair exactly as the interrupted one did.
        """
        return np.asarray(X, dtype=np.float64)

    def vary(self, X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Problem-specific variation of offspring (n, n_var) after the generic operators; identity by
        default.

        It must draw its randomness only from `rng` (the job's own generator) and draw nothing when it
        does nothing, so jobs that do not use it stay bit-identical to the ones stored before it existed.
        """
        return np.asarray(X, dtype=np.float64)

    def describe(self) -> dict[str, Any]:
        """A JSON-able description (for the API and the job's recorded configuration)."""
        return {
            "name": self.name,
            "config": jsonable(self.config),
            "var_names": list(self.var_names),
            "xl": self.xl.tolist(),
            "xu": self.xu.tolist(),
            "objective_names": list(self.objective_names),
            "constraint_names": list(self.constraint_names),
        }
