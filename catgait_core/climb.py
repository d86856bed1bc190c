"""Speed climb: a chain of fixed-speed searches, each pinned to a faster speed window than the last.

One fixed-speed search over the whole speed range spends its budget where gaits already walk: the
torque objective pulls its front towards slow gaits and most neighbours of a fast gait fall. A search
pinned to a speed window spends all of it in that window. The climb runs a first, open search (the
slow end of the front) and then pinned *stages*, each seeded with the reference walk's speed ladder
and with the fastest genomes that walked (did not fall, did not drift) in the stages before it,
their target speed moved into the new window. Its front is the feasible, non-dominated union of every
stage's final population.

This module is the plan only (stages, seeds, the next window, the union front): pure functions over
numbers, so the same climb runs through the REST API (`catgait climb`) and in-process (the front
benchmark), and a climb restarted after a crash recomputes the same stages from the same results.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from catgait_core import genome
from catgait_core.gaits import speed_ladder
from catgait_core.reference import reference_genome

I_SPEED = genome.VAR_NAMES.index("speed")

#: The stages that took the front benchmark's climb past 2 m/s: 5 904 rollouts (docs/science.md §7).
DEFAULT_STAGES = "open:40x30,1.4-1.6:24x12,1.65-1.85:24x12,1.9-2.1:24x12,auto:32x15*8"

#: An `auto` stage's window, from the fastest feasible speed v found so far: [v + GAP, v + GAP + WIDTH].
AUTO_GAP = 0.05
AUTO_WIDTH = 0.45


@dataclass(frozen=True)
class Stage:
    """One search of the climb: its speed window (None = the genome's bound) and its size.

    `auto` stages take their window from the results before them (`window_after`)."""

    pop: int
    generations: int
    speed_min: float | None = None
    speed_max: float | None = None
    auto: bool = False

    @property
    def rollouts(self) -> int:
        return self.pop * self.generations


@dataclass(frozen=True)
class StageOutcome:
    """What a finished stage hands to the next: its final population, scored.

    `walked` is "neither fell nor drifted" (it may still break the motor-limit rule): such gaits are
    the ones worth continuing from, feasible or not."""

    X: np.ndarray  # (n, 43) genomes
    torque: np.ndarray  # (n,) Gamma_T
    speed: np.ndarray  # (n,) measured mean speed (m/s)
    feasible: np.ndarray  # (n,) bool
    walked: np.ndarray  # (n,) bool

    @classmethod
    def from_population(cls, X: np.ndarray, F: np.ndarray, G: np.ndarray,
                        constraint_names: tuple[str, ...] | list[str]) -> StageOutcome:
        """From a fixed-speed population: F = (Gamma_T, -speed), G in the problem's constraint order."""
        X, F, G = (np.asarray(a, dtype=np.float64) for a in (X, F, G))
        G = G.reshape(len(X), -1)
        names = list(constraint_names)
        walked = (G[:, names.index("fall")] <= 0) & (G[:, names.index("lateral_drift")] <= 0)
        return cls(X=X.reshape(len(X), -1), torque=F[:, 0].copy(), speed=-F[:, 1],
                   feasible=np.asarray((G <= 0).all(axis=1)), walked=walked)


_STAGE = re.compile(
    r"^\s*(?:(?P<lo>\d+(?:\.\d+)?)?-(?P<hi>\d+(?:\.\d+)?)?|(?P<open>open)|(?P<auto>auto))\s*:\s*(?P<pop>\d+)\s*x\s*"
    r"(?P<gens>\d+)\s*(?:\*\s*(?P<rep>\d+))?\s*$"
)


def parse_stages(text: str) -> list[Stage]:
    """`"open:40x30, 1.9-2.1:24x12, auto:32x12*3"`: comma-separated `window:POPxGENS[*REPEAT]`, where
    the window is `lo-hi` in m/s (a side may be empty: the genome's bound), `open` (the whole range)
    or `auto` (`window_after`)."""
    stages: list[Stage] = []
    for part in text.split(","):
        m = _STAGE.match(part)
        if not m:
            raise ValueError(f"bad stage {part.strip()!r}: expected lo-hi, open or auto, then :POPxGENS[*N]")
        lo = float(m["lo"]) if m["lo"] else None
        hi = float(m["hi"]) if m["hi"] else None
        if lo is not None and hi is not None and lo > hi:
            raise ValueError(f"bad stage {part.strip()!r}: speed window {lo} > {hi}")
        pop, gens = int(m["pop"]), int(m["gens"])
        if pop < 4 or gens < 1:
            raise ValueError(f"bad stage {part.strip()!r}: population must be >= 4 and generations >= 1")
        stage = Stage(pop=pop, generations=gens, speed_min=lo, speed_max=hi, auto=bool(m["auto"]))
        stages.extend([stage] * int(m["rep"] or 1))
    if not stages:
        raise ValueError("a climb needs at least one stage")
    return stages


def fastest_feasible(outcomes: list[StageOutcome]) -> float:
    """The fastest measured speed of a feasible member over the stages so far (0 if none)."""
    speeds = [o.speed[o.feasible] for o in outcomes if o.feasible.any()]
    return float(np.concatenate(speeds).max()) if speeds else 0.0


def window_after(stage: Stage, outcomes: list[StageOutcome]) -> tuple[float | None, float | None]:
    """The stage's speed window: its own, or for `auto` the next one above the fastest feasible gait."""
    if not stage.auto:
        return stage.speed_min, stage.speed_max
    xl, xu = genome.bounds()
    lo = min(fastest_feasible(outcomes) + AUTO_GAP, float(xu[I_SPEED]) - AUTO_WIDTH)
    lo = max(lo, float(xl[I_SPEED]))
    return round(lo, 3), round(lo + AUTO_WIDTH, 3)


def carriers(outcomes: list[StageOutcome], k: int) -> np.ndarray:
    """The k fastest distinct genomes that walked, over all stages (faster first; ties: earlier first)."""
    if not outcomes:
        return np.empty((0, genome.N_VAR))
    X = np.vstack([o.X[o.walked] for o in outcomes])
    speed = np.concatenate([o.speed[o.walked] for o in outcomes])
    _, first = np.unique(X, axis=0, return_index=True)
    first.sort()
    X, speed = X[first], speed[first]
    order = np.argsort(-speed, kind="stable")[:k]
    return X[order]


def stage_seeds(outcomes: list[StageOutcome], window: tuple[float | None, float | None],
                k: int, limit: int) -> list[list[float]]:
    """Generation-1 seeds of a stage, at most `limit`: the carriers of the stages before, each with its
    target speed moved into the window (stride kept, so its cycle quickens), then the reference walk
    and those of its speed ladder inside the window."""
    xl, xu = genome.bounds()
    lo = float(xl[I_SPEED]) if window[0] is None else window[0]
    hi = float(xu[I_SPEED]) if window[1] is None else window[1]
    carried = carriers(outcomes, k)
    carried[:, I_SPEED] = np.clip(carried[:, I_SPEED], lo, hi)
    X = np.vstack([carried, reference_genome()[None, :], speed_ladder()])
    inside = (X[:, I_SPEED] >= lo) & (X[:, I_SPEED] <= hi)
    return [[float(v) for v in x] for x in X[inside][:limit]]


def union_front(outcomes: list[StageOutcome]) -> tuple[np.ndarray, np.ndarray]:
    """(X, F) of the feasible non-dominated members over every stage, F = (Gamma_T, -speed), slow first."""
    from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

    X = np.vstack([o.X[o.feasible] for o in outcomes]) if outcomes else np.empty((0, genome.N_VAR))
    F = (np.vstack([np.column_stack([o.torque, -o.speed])[o.feasible] for o in outcomes])
         if outcomes else np.empty((0, 2)))
    if not len(F):
        return X, F
    front = NonDominatedSorting().do(F, only_non_dominated_front=True)
    front = front[np.lexsort((F[front, 0], -F[front, 1]))]
    return X[front], F[front]
