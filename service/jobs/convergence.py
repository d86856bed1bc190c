"""A committed generation's convergence point: per-objective best / top-P statistics over its feasible
members and its hypervolume against the job's reference point. Pure functions of the generation's F
and CV (and of the reference), so the commit can store the point and the history only reads it.

Hypervolume is computed with pymoo's `HV` indicator over the *feasible* members of a generation (CV <= 0),
after normalising each objective to the box between an ideal point z and a reference point r:
f' = (f - z) / (r - z), reference point (1, ..., 1). So the value is the fraction of the box [z, r]
that the population dominates: 0 when no feasible member beats r in every objective, ~0.97 for the
true ZDT1 front. It can exceed 1 only if some member beats the ideal point (which is a scale, not a
bound, for fixed-speed's speed). Reference points:

- zdt1, zdt2: z = (0, 0), r = (1.1, 11): f1 = x1 is in [0, 1] and f2 <= g <= 10; r is the upper
  bound plus 10 % of the range, so every member that is not the worst possible counts.
- zdt3: z = (0, -1), r = (1.1, 11) (its f2 dips to about -0.77).
- fixed-speed: torque z = 0, r = 12 * F_max**2 (every joint at the motor's force limit for the whole
  trial: the objective's upper bound; F_max from the job's frozen simulation settings); speed (minus
  the mean forward speed) z = -(upper bound of the genome's target speed), r = 0: a gait that does
  not move forward adds nothing.
- any other problem (cpg-gru): z = min and r = max + 10 % of the range (+1 where the range is 0) of
  the feasible objectives of the job's first generation that has a feasible member. Committed
  generations are immutable and commit in order, so this point never changes once chosen, and it is
  known when the first feasible generation commits: every later commit can score against it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymoo.indicators.hv import HV

from service.jobs.description import ProblemDescription

TOP_FRACTIONS = {"top10": 0.10, "top20": 0.20, "top50": 0.50}
STAT_KEYS = ("best", *TOP_FRACTIONS)
ZDT_RULE = "bounds: ideal = objective lower bounds, reference = upper bounds + 10 % of the range"
FIXED_SPEED_RULE = (
    "torque: ideal 0, reference 12 * force_limit^2 (every joint saturated all trial); "
    "speed: ideal -(max target speed of the genome), reference 0 (no forward progress)"
)
FIRST_GEN_RULE = (
    "first generation with a feasible member: ideal = min, reference = max + 10 % of the range (+1 if zero)"
)
N_JOINTS = 12


@dataclass(frozen=True)
class HVReference:
    ideal: np.ndarray
    reference: np.ndarray
    rule: str


def rule_for(problem: str) -> str:
    if problem.startswith("zdt"):
        return ZDT_RULE
    if problem == "fixed-speed":
        return FIXED_SPEED_RULE
    return FIRST_GEN_RULE


def static_reference(problem: str, description: ProblemDescription) -> HVReference | None:
    """The reference of a problem that has one from its bounds; None for the first-generation rule."""
    if problem in ("zdt1", "zdt2"):
        return HVReference(np.array([0.0, 0.0]), np.array([1.1, 11.0]), ZDT_RULE)
    if problem == "zdt3":
        return HVReference(np.array([0.0, -1.0]), np.array([1.1, 11.0]), ZDT_RULE)
    if problem == "fixed-speed":
        sim = description.config.get("sim") or {}
        force_limit = float(sim.get("force_limit", 3.0))
        names = description.var_names
        v_max = float(description.xu[names.index("speed")]) if "speed" in names else 2.0
        return HVReference(np.array([0.0, -v_max]), np.array([N_JOINTS * force_limit**2, 0.0]), FIXED_SPEED_RULE)
    return None


def reference_from_population(F: np.ndarray, CV: np.ndarray) -> HVReference | None:
    """The first-generation rule applied to one population (None if it has no feasible member)."""
    feasible = F[np.asarray(CV).reshape(-1) <= 0.0]
    if len(feasible) == 0:
        return None
    lo, hi = feasible.min(axis=0), feasible.max(axis=0)
    span = hi - lo
    return HVReference(lo, hi + np.where(span > 0, 0.1 * span, 1.0), FIRST_GEN_RULE)


def hypervolume(F: np.ndarray, CV: np.ndarray, ref: HVReference) -> float:
    """Normalised hypervolume of the feasible rows of F (0.0 when none is feasible or none beats r)."""
    F = np.asarray(F, dtype=np.float64).reshape(len(CV), -1)
    feasible = F[(np.asarray(CV).reshape(-1) <= 0.0) & np.all(np.isfinite(F), axis=1)]
    if len(feasible) == 0:
        return 0.0
    scaled = (feasible - ref.ideal) / (ref.reference - ref.ideal)
    scaled = scaled[np.all(scaled < 1.0, axis=1)]
    if len(scaled) == 0:
        return 0.0
    return float(HV(ref_point=np.ones(scaled.shape[1]))(scaled))


def objective_stats(F: np.ndarray, CV: np.ndarray) -> tuple[int, list[dict[str, float]] | None]:
    """(number feasible, per objective in column order {best, top10, top20, top50}): over the feasible
    members (CV <= 0), best = minimum and topP = mean of the best ceil(P % of them) values (at least one)."""
    feasible = np.asarray(F)[np.asarray(CV).reshape(-1) <= 0.0]
    n = len(feasible)
    if n == 0:
        return 0, None
    out: list[dict[str, float]] = []
    for j in range(feasible.shape[1]):
        v = np.sort(feasible[:, j])
        tops = {k: float(v[: max(1, math.ceil(frac * n))].mean()) for k, frac in TOP_FRACTIONS.items()}
        out.append({"best": float(v[0]), **tops})
    return n, out


def next_reference(static: HVReference | None, previous: HVReference | None, F: np.ndarray,
                   CV: np.ndarray) -> HVReference | None:
    """The job's reference once this generation is committed: the problem's own, else the one already
    chosen by an earlier generation, else this generation's if it has a feasible member."""
    if static is not None:
        return static
    return previous if previous is not None else reference_from_population(F, CV)


def score_generation(F: np.ndarray, CV: np.ndarray, ref: HVReference | None) -> dict[str, Any]:
    """The stored point of one generation: n_feasible, per-objective statistics (None if nothing is
    feasible), hypervolume and the reference it was computed against (None while the job has none)."""
    F = np.asarray(F, dtype=np.float64).reshape(len(np.asarray(CV).reshape(-1)), -1)
    n_feasible, stats = objective_stats(F, CV)
    return {
        "n_feasible": n_feasible,
        "objectives": stats,
        "hypervolume": None if ref is None else hypervolume(F, CV, ref),
        "hv_reference": None if ref is None else {"ideal": ref.ideal.tolist(), "reference": ref.reference.tolist()},
    }


# A point as stored: float64 [n_feasible, has reference, hypervolume, ideal (k), reference (k),
# best/top10/top20/top50 of each of the k objectives], NaN where a part is absent. Raw floats and not
# JSON: decoding a point's 15 JSON floats cost more than the rest of its cold read, and every value
# (inf included) keeps its exact bits.
def encode_point(point: dict[str, Any]) -> np.ndarray:
    """`score_generation`'s point as the flat float64 array that is stored."""
    ref, stats = point["hv_reference"], point["objectives"]
    k = len(ref["ideal"]) if ref is not None else len(stats or [])
    nan = [math.nan] * k
    hv = point["hypervolume"]
    values = [float(point["n_feasible"]), 0.0 if ref is None else 1.0, math.nan if hv is None else hv]
    values += nan + nan if ref is None else [*ref["ideal"], *ref["reference"]]
    values += nan * len(STAT_KEYS) if stats is None else [s[key] for s in stats for key in STAT_KEYS]
    return np.asarray(values, dtype=np.float64)


def decode_point(stored: np.ndarray) -> dict[str, Any]:
    """Inverse of `encode_point`: the point as `score_generation` returned it."""
    v = stored.tolist()
    k = (len(v) - 3) // (2 + len(STAT_KEYS))
    n_feasible, has_ref = int(v[0]), v[1] == 1.0
    flat = v[3 + 2 * k:]
    return {
        "n_feasible": n_feasible,
        "objectives": None if n_feasible == 0 else [
            dict(zip(STAT_KEYS, flat[j * len(STAT_KEYS):(j + 1) * len(STAT_KEYS)], strict=True)) for j in range(k)],
        "hypervolume": v[2] if has_ref else None,
        "hv_reference": {"ideal": v[3:3 + k], "reference": v[3 + k:3 + 2 * k]} if has_ref else None,
    }


def stored_reference(point: dict[str, Any] | None) -> HVReference | None:
    """The first-generation reference a stored point was scored against (None if none or no point)."""
    got = None if point is None else point.get("hv_reference")
    if got is None:
        return None
    return HVReference(np.asarray(got["ideal"], dtype=np.float64), np.asarray(got["reference"], dtype=np.float64),
                       FIRST_GEN_RULE)


def stored_hypervolume(point: dict[str, Any], ref: HVReference | None) -> tuple[bool, float | None]:
    """(whether it can be served, the hypervolume against `ref`) of a stored point: None without a
    reference, 0.0 without a feasible member (whatever the reference: a generation committed before
    the first feasible one has none), else the stored value if it was scored against `ref` exactly."""
    if ref is None:
        return True, None
    if point["n_feasible"] == 0:
        return True, 0.0
    got = point.get("hv_reference")
    if got is not None and got["ideal"] == ref.ideal.tolist() and got["reference"] == ref.reference.tolist():
        return True, point["hypervolume"]
    return False, None
