"""The convergence history: per committed generation hypervolume and best / top-P objective
statistics, as the generation's commit stored them (`service.jobs.convergence`), cached where
generations are final."""

from __future__ import annotations

import threading
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.api import hypervolume as hvmod
from service.api.hypervolume import generation_hv, hv_reference
from service.api.schemas import (
    HistoryOut,
    HistoryPoint,
    HVReferenceOut,
    ObjectiveStats,
)
from service.jobs import convergence
from service.storage import reads
from service.storage.reads import JobView

STATISTIC = (
    "per objective, over the feasible members (CV <= 0) of the generation's population (the survivors): "
    "best = minimum; topP = mean of the best ceil(P % of the feasible members) values (at least one), "
    "as the top 10/20/50 % convergence curves of the thesis, Fig. 10a/b; objectives are minimised"
)


def _named(stats: list[dict[str, float]] | None, names: list[str]) -> dict[str, ObjectiveStats] | None:
    return None if stats is None else {name: ObjectiveStats(**s) for name, s in zip(names, stats, strict=False)}


def objective_stats(F: np.ndarray, CV: np.ndarray, names: list[str]) -> tuple[int, dict[str, ObjectiveStats] | None]:
    """(number feasible, per-objective best/top10/top20/top50) as defined in STATISTIC."""
    n, stats = convergence.objective_stats(F, CV)
    return n, _named(stats, names)


# History points of generations older than the newest are immutable (retention has already run on
# them): a poll of a 2000-generation job then reads and scores only what it has not seen.
HISTORY_POINTS = hvmod.LRUCache(maxsize=50_000)


def downsample(gens: list[int], max_points: int) -> list[int]:
    """At most `max_points` of `gens`, evenly spread, always the first and the last."""
    if len(gens) <= max_points:
        return gens
    picks = np.unique(np.round(np.linspace(0, len(gens) - 1, max_points)).astype(int))
    return [gens[i] for i in picks]


# (gen, n_eval) of committed generations never change: kept per job, only newer ones read (a poll
# then reads a key range, not 2000 rows). The first read of a process is cheap too: on SQLite the
# scalars come before the genome blobs in a row (migration 0006; it was 1.1 s on a thesis-sized job).
GENERATION_COUNTERS = hvmod.LRUCache(maxsize=256)


def _counters(session: Session, job: JobView, cache_ns: str) -> list[tuple[int, int]]:
    entry: dict[str, Any] = GENERATION_COUNTERS.get_or_compute(
        ("counters", cache_ns, job.id, job.created_at), lambda: {"rows": [], "lock": threading.Lock()})
    with entry["lock"]:
        rows: list[tuple[int, int]] = entry["rows"]
        rows.extend(reads.generation_counters(session, job_id=job.id, since_gen=rows[-1][0] if rows else 0))
        return list(rows)


def history_out(
    session: Session, job_id: int, cache_ns: str, since: int = 1, max_points: int | None = None
) -> HistoryOut:
    """Generations >= `since` (for incremental polling), at most `max_points` of them evenly spread
    when given (a 2000-generation job: read and score only those); evaluations per generation are
    the deltas of NSGA-II's cumulative count, read from the scalar counters of every generation."""
    job = reads.get_job(session, job_id=job_id)
    d = job.description
    names = list(d.objective_names)
    ref = hv_reference(session, job, cache_ns)
    points: list[HistoryPoint] = []
    counters = [c for c in _counters(session, job, cache_ns) if c[0] > max(0, since - 2)]
    in_gen_of: dict[int, int] = {}
    prev_eval: int | None = None
    for g, n_eval in counters:
        in_gen_of[g] = n_eval - prev_eval if prev_eval is not None else n_eval
        prev_eval = n_eval
    wanted = [g for g, _ in counters if g >= since]
    if max_points is not None:
        wanted = downsample(wanted, max_points)
    newest = counters[-1][0] if counters else 0
    key = ("history", cache_ns, job.id, job.created_at)
    cached = {g: p for g in wanted if (p := HISTORY_POINTS.get((*key, g))) is not None}
    missing = [g for g in wanted if g not in cached]
    stored = reads.history_points(session, job_id=job_id, since_gen=since - 1, gens=missing) if missing else []
    # a point stored at commit is served as it is; a generation without one (committed by code that
    # stored none) or scored against another reference than today's is scored from F and CV, as
    # every point used to be
    served = {r.gen: convergence.stored_hypervolume(r.point, ref) for r in stored if r.point is not None}
    unscored = [r.gen for r in stored if not served.get(r.gen, (False,))[0]]
    objectives = {r.gen: r for r in reads.history(session, job_id=job_id, gens=unscored)} if unscored else {}
    for r in stored:
        n_eval = int(r.n_eval or 0)
        if r.point is not None and r.gen not in objectives:
            n_feasible, stats, hv = r.point["n_feasible"], _named(r.point["objectives"], names), served[r.gen][1]
        else:
            o = objectives[r.gen]
            F = np.asarray(o.F).reshape(len(o.F), -1)
            CV = np.asarray(o.CV).reshape(-1)
            n_feasible, stats = objective_stats(F, CV, names)
            hv = generation_hv(session, job, r.gen, cache_ns, F=F, CV=CV) if ref is not None else None
        points.append(
            HistoryPoint(
                generation=r.gen,
                evaluations=n_eval,
                evaluations_in_generation=in_gen_of.get(r.gen, n_eval),
                wall_s=r.wall_s,
                eval_s=r.eval_s,
                committed_at=float(r.committed_at or 0.0),
                n_feasible=n_feasible,
                hypervolume=hv,
                objectives=stats,
                genomes_retained=r.genomes_kept,
            )
        )
        if r.gen < newest and ref is not None:
            HISTORY_POINTS.put((*key, r.gen), points[-1])
    points = sorted([*points, *cached.values()], key=lambda p: p.generation)
    return HistoryOut(
        job_id=job.id,
        objective_names=names,
        statistic=STATISTIC,
        hypervolume_reference=None
        if ref is None
        else HVReferenceOut(ideal=ref.ideal.tolist(), reference=ref.reference.tolist(), rule=ref.rule),
        generations=points,
    )
