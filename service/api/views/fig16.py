"""The thesis's Fig. 16 of a cpg-gru job, read from storage: the seeded initialised genome and the best
optimised member, each with the speed trace and realised gait its rollout stored.

The initialised genome is the job's seed (generation 1, member 0 of a job submitted with
`seed_with_reference` and an `init_genome`, as `catgait init-cpg` writes it). The best optimised
member is the feasible member of the latest committed generation with the lowest speed-tracking
error; if none is feasible, the lowest error of all, marked infeasible. Nothing is re-simulated, so
the dashboard and `catgait report` show exactly what the optimiser evaluated, and the read costs two
evaluation rows whatever the population size (the best is chosen from the population's objectives).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.storage import reads

SEED = (1, 0)  # (generation, index) of the seeded initialised genome
LEGS = ("FL", "FR", "HL", "HR")


class Fig16Unavailable(ValueError):
    """The job cannot draw Fig. 16: not a seeded cpg-gru job, or its rollouts stored no speed trace."""


def check_seeded(job_id: int, spec: dict[str, Any]) -> None:
    config = spec.get("problem_config") or spec.get("config") or {}
    if not spec.get("seed_with_reference") or config.get("init_genome") is None:
        raise Fig16Unavailable(
            f"job {job_id}: Fig. 16 needs a cpg-gru job seeded with an initialised genome "
            "(seed_with_reference and problem_config.init_genome, from `catgait init-cpg`)"
        )


def _finite(v: Any) -> float | None:
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def gait_summary(metrics: dict[str, Any]) -> dict[str, Any]:
    """The realised gait of a rollout (after its 1 s warm-up): duty factor and touchdown phase after FL
    per leg, and the stride frequency; None where the readout found no stride (then no phase either)."""
    frequency = _finite(metrics.get("stride_frequency"))
    origin = 0.0 if frequency is not None else None  # FL is the phase origin once a stride was seen
    return {
        "legs": list(LEGS),
        "duty": {leg: _finite(metrics.get(f"duty_{leg}")) for leg in LEGS},
        "phase": {leg: origin if leg == "FL" else _finite(metrics.get(f"phase_{leg}")) for leg in LEGS},
        "stride_frequency": frequency,
    }


def run_entry(
    label: str, gen: int, index: int, objectives: list[float], cv: float, metrics: dict[str, Any]
) -> dict[str, Any]:
    """One panel's data; Fig16Unavailable if the rollout stored no speed trace."""
    trace = metrics.get("speed_trace")
    if not isinstance(trace, dict) or "achieved" not in trace:
        raise Fig16Unavailable(f"{label} (generation {gen}, member {index}) has no stored speed trace")
    return {"label": label, "generation": gen, "index": index, "torque": float(objectives[0]),
            "speed_error": float(objectives[1]), "feasible": bool(cv <= 0), "fall_time": metrics.get("fall_time"),
            "fall_speed": metrics.get("fall_speed"), "dt": float(trace["dt"]),
            "target": list(trace["target"]), "achieved": list(trace["achieved"]), "gait": gait_summary(metrics)}


def best_position(F: np.ndarray, CV: np.ndarray, origin: np.ndarray) -> int:
    """Population position of the lowest speed error among the feasible members, else among all;
    ties go to the earliest (generation, index), so the choice does not depend on storage order."""
    feasible = np.flatnonzero(CV <= 0)
    pool = feasible if feasible.size else np.arange(len(CV))
    return int(min(pool, key=lambda k: (float(F[k, 1]), int(origin[k, 0]), int(origin[k, 1]))))


def fig16_runs(session: Session, *, job_id: int) -> tuple[int, list[dict[str, Any]]]:
    """(latest committed generation, [initialised, best optimised]). JobNotFound for an unknown job
    or one without a committed generation; Fig16Unavailable for one that is not a seeded cpg-gru job."""
    job = reads.get_job(session, job_id=job_id)
    if job.problem != "cpg-gru":
        raise Fig16Unavailable(f"job {job_id}: Fig. 16 is drawn for cpg-gru jobs, this one is {job.problem}")
    check_seeded(job_id, job.job_spec.model_dump())
    pop = reads.get_population(session, job_id=job_id, with_x=False)
    seed = reads.get_individual(session, job_id=job_id, gen=SEED[0], index=SEED[1])
    n = len(pop.F)
    F, CV, origin = pop.F.reshape(n, -1), pop.CV.reshape(-1), pop.origin.reshape(n, 2)
    k = best_position(F, CV, origin)
    key = (int(origin[k, 0]), int(origin[k, 1]))
    ev = reads.evaluations_by_key(session, job_id=job_id, keys=np.array([key])).get(key)
    if seed.f is None:
        raise Fig16Unavailable(f"job {job_id}: the initialised genome (generation 1, member 0) has no result")
    seed_cv = max([0.0, *(float(v) for v in np.asarray(seed.g).reshape(-1))]) if seed.g is not None else math.inf
    initial = run_entry("initialised", seed.gen, seed.index, [float(v) for v in np.asarray(seed.f).reshape(-1)],
                        seed_cv, seed.metrics or {})
    label = "best optimised" if CV[k] <= 0 else "best optimised (infeasible)"
    best = run_entry(label, key[0], key[1], [float(v) for v in F[k]], float(CV[k]), (ev.metrics if ev else None) or {})
    return pop.gen, [initial, best]
