"""Turn committed storage reads into API response models (and compute what the API adds: hypervolume,
convergence statistics). Routes stay thin; everything here reads, nothing writes."""

from __future__ import annotations

import math
import threading
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.api import hypervolume as hvmod
from service.api.schemas import (
    EvaluationsOut,
    FailedEvaluationOut,
    HistoryOut,
    HistoryPoint,
    HVReferenceOut,
    IndividualOut,
    JobOut,
    MemberOut,
    MembersOut,
    ObjectiveStats,
    Origin,
    PopulationOut,
    WorkerOut,
)
from service.storage import reads
from service.storage.reads import JobView

TOP_FRACTIONS = {"top10": 0.10, "top20": 0.20, "top50": 0.50}
STATISTIC = (
    "per objective, over the feasible members (CV <= 0) of the generation's population (the survivors): "
    "best = minimum; topP = mean of the best ceil(P % of the feasible members) values (at least one), "
    "as the top 10/20/50 % convergence curves of the thesis, Fig. 10a/b; objectives are minimised"
)


class GenomesPruned(LookupError):
    """Genomes asked for were removed by the retention policy (objectives remain)."""


def retention_note(job: JobView, gen: int) -> str:
    k = job.job_spec.keep_every_k
    return (
        f"genomes of job {job.id} generation {gen} were pruned by the retention policy (keep_every_k={k}): "
        f"genomes of whole populations are kept for generation 1, every generation divisible by {k} and the latest "
        "committed generation; the genomes of every generation's first front (GET .../pareto?generation=N) and of "
        "the Pareto archive are always kept, as are objectives and constraints of every generation"
    )


def _floats(a: np.ndarray) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in np.asarray(a, dtype=np.float64).reshape(-1)]


def _rows(a: np.ndarray | None, n: int) -> list[list[float]]:
    """`a` as n rows; n may be 0 (an empty first front is a normal answer, not an error)."""
    if a is None or n == 0:
        return []
    return np.asarray(a, dtype=np.float64).reshape(n, -1).tolist()


# -------------------------------------------------------------------------------------- hypervolume


def hv_reference(session: Session, job: JobView, cache_ns: str) -> hvmod.HVReference | None:
    ref = hvmod.static_reference(job.problem, job.description)
    if ref is not None:
        return ref
    key = ("ref", cache_ns, job.id, job.created_at)
    found = hvmod.HV_CACHE.get_or_compute(key, lambda: reads.first_feasible_objectives(session, job_id=job.id))
    if found is None:  # nothing feasible yet: do not keep the miss, a later generation may fix it
        hvmod.HV_CACHE.discard(key)
        return None
    _, F, CV = found
    return hvmod.reference_from_population(F, CV)


def generation_hv(
    session: Session, job: JobView, gen: int, cache_ns: str, F: np.ndarray | None = None, CV: np.ndarray | None = None
) -> float | None:
    """HV of committed generation `gen` (cached; F/CV may be passed when already loaded)."""
    ref = hv_reference(session, job, cache_ns)
    if ref is None:
        return None

    def compute() -> float | None:
        nonlocal F, CV
        if F is None or CV is None:
            got = reads.generation_objectives(session, job_id=job.id, gen=gen)
            if got is None:
                return None
            F, CV = got
        return hvmod.hypervolume(F, CV, ref)

    return hvmod.HV_CACHE.get_or_compute(("hv", cache_ns, job.id, job.created_at, gen), compute)


# --------------------------------------------------------------------------------------------- jobs


def job_out(session: Session, job_id: int, cache_ns: str) -> JobOut:
    p = reads.job_progress(session, job_id=job_id)
    job = p.job
    d = job.description
    hv = generation_hv(session, job, p.generations_done, cache_ns) if p.generations_done > 0 else None
    return JobOut(
        id=job.id,
        name=job.name,
        problem=job.problem,
        status=job.status,  # type: ignore[arg-type]
        spec=dict(job.spec),
        problem_settings=dict(d.config),
        objective_names=list(d.objective_names),
        constraint_names=list(d.constraint_names),
        n_var=d.n_var,
        generation=p.generations_done,
        generations_total=p.generations_total,
        evaluations_done=p.evaluations_done,
        evaluations_per_s=p.evals_per_s,
        eta_s=p.eta_s,
        hypervolume=hv,
        pending_generation=p.pending_generation,
        pending_done=p.pending_done,
        pending_total=p.pending_total,
        created_at=job.created_at,
        started_at=job.started_at,
        finished_at=job.finished_at,
        updated_at=job.updated_at,
        lease_owner=job.lease_owner,
        error=job.error,
    )


# -------------------------------------------------------------------------------------- populations


def population_out(
    session: Session,
    job: JobView,
    pop: reads.Population,
    cache_ns: str,
    positions: np.ndarray | None = None,
    *,
    with_genomes: bool = True,
    genes: np.ndarray | None = None,
) -> PopulationOut:
    """`pop` (or its members at `positions`) as the API returns it. `with_genomes=False`: no genomes
    (`pop.X` may then be None although they are stored: `pop.genomes_stored` says whether they are);
    `genes`: only these genome columns, in this order."""
    d = job.description
    n_all = len(pop.F)
    sel = np.arange(n_all) if positions is None else np.asarray(positions, dtype=np.int64)
    F = pop.F.reshape(n_all, -1)
    CV = pop.CV.reshape(-1)
    hv = generation_hv(session, job, pop.gen, cache_ns, F=F, CV=CV)  # of the whole population
    n = len(sel)
    X = None if pop.X is None else pop.X.reshape(n_all, -1)[sel]
    origin = pop.origin.reshape(n_all, 2)[sel]
    retained = pop.genomes_stored
    if not retained and n and positions is not None:  # a pruned generation's front: its genomes are kept
        if with_genomes:
            kept = reads.front_genomes(session, job_id=job.id, keys=origin)
            if len(kept) == n:
                X = np.array([kept[(int(g), int(i))] for g, i in origin], dtype=np.float64).reshape(n, -1)
                retained = True
        else:
            retained = reads.front_genomes_stored(session, job_id=job.id, keys=origin) == n
    if X is not None and genes is not None:
        X = X[:, genes]
    if not with_genomes:
        X = None
    note = None
    if X is None:
        note = OMITTED_NOTE if retained and not with_genomes else retention_note(job, pop.gen)
    return PopulationOut(
        job_id=job.id,
        generation=pop.gen,
        size=n,
        positions=[int(i) for i in sel],
        objective_names=list(d.objective_names),
        constraint_names=list(d.constraint_names),
        var_names=list(d.var_names),
        genomes=None if X is None else _rows(X, n),
        genomes_retained=retained,
        genome_note=note,
        gene_indices=None if genes is None or X is None else [int(i) for i in genes],
        objectives=_rows(F[sel], n),
        constraints=_rows(pop.G.reshape(n_all, -1)[sel], n),
        cv=[float(v) for v in CV[sel]],
        rank=[int(v) for v in pop.rank.reshape(-1)[sel]],
        crowding=_floats(pop.crowding.reshape(-1)[sel]),
        origin=[Origin(generation=int(g), index=int(i)) for g, i in origin],
        evaluations=pop.n_eval,
        committed_at=pop.committed_at,
        wall_s=pop.wall_s,
        hypervolume=hv,
    )


OMITTED_NOTE = "genomes left out at the request's asking (genomes=false); genomes_retained says whether they are stored"


def parse_genes(text: str | None, n_var: int) -> np.ndarray | None:
    """Gene columns from `i,j,a-b` (indices from 0, ranges inclusive), in the order given; None for
    all. ValueError naming the first index outside 0..n_var-1 (the format is checked by the route)."""
    if text is None:
        return None
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        a, b = int(lo), int(hi or lo)
        if b < a:
            raise ValueError(f"gene range {part} is empty (write the lower index first)")
        if b >= n_var:
            raise ValueError(f"gene index {b} is out of range: genomes of this problem have {n_var} genes "
                             f"(0..{n_var - 1})")
        out.extend(range(a, b + 1))
        if len(out) > 100_000:
            raise ValueError("at most 100000 gene indices")
    return np.asarray(out, dtype=np.int64)


def first_front_positions(pop: reads.Population) -> np.ndarray:
    return np.flatnonzero(pop.rank.reshape(-1) == 0)


# ------------------------------------------------------------------------------------------ history


def objective_stats(F: np.ndarray, CV: np.ndarray, names: list[str]) -> tuple[int, dict[str, ObjectiveStats] | None]:
    """(number feasible, per-objective best/top10/top20/top50) as defined in STATISTIC."""
    feasible = F[np.asarray(CV).reshape(-1) <= 0.0]
    n = len(feasible)
    if n == 0:
        return 0, None
    out: dict[str, ObjectiveStats] = {}
    for j, name in enumerate(names):
        v = np.sort(feasible[:, j])
        tops = {k: float(v[: max(1, math.ceil(frac * n))].mean()) for k, frac in TOP_FRACTIONS.items()}
        out[name] = ObjectiveStats(best=float(v[0]), **tops)
    return n, out


class _PointCache(hvmod.LRUCache):
    def get(self, key: Any) -> Any:
        with self._lock:
            if key in self._data:
                self._data.move_to_end(key)
                return self._data[key]
        return None

    def put(self, key: Any, value: Any) -> None:
        self.get_or_compute(key, lambda: value)


# History points of generations older than the newest are immutable (retention has already run on
# them): a poll of a 2000-generation job then reads and scores only what it has not seen.
HISTORY_POINTS = _PointCache(maxsize=50_000)


def downsample(gens: list[int], max_points: int) -> list[int]:
    """At most `max_points` of `gens`, evenly spread, always the first and the last."""
    if len(gens) <= max_points:
        return gens
    picks = np.unique(np.round(np.linspace(0, len(gens) - 1, max_points)).astype(int))
    return [gens[i] for i in picks]


# (gen, n_eval) of committed generations never change: kept per job, only newer ones read. On SQLite
# a generation row's scalars lie after its genome blobs, so reading n_eval of all 2000 rows of a
# thesis-sized job walks every kept 19 MB blob (1.1 s per request); the new rows are a key range.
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
    rows = reads.history(session, job_id=job_id, since_gen=since - 1, gens=missing) if missing else []
    for r in rows:
        n_eval = int(r.n_eval or 0)
        in_gen = in_gen_of.get(r.gen, n_eval)
        F = np.asarray(r.F).reshape(len(r.F), -1)
        CV = np.asarray(r.CV).reshape(-1)
        n_feasible, stats = objective_stats(F, CV, names)
        points.append(
            HistoryPoint(
                generation=r.gen,
                evaluations=n_eval,
                evaluations_in_generation=in_gen,
                wall_s=r.wall_s,
                eval_s=r.eval_s,
                committed_at=float(r.committed_at or 0.0),
                n_feasible=n_feasible,
                hypervolume=generation_hv(session, job, r.gen, cache_ns, F=F, CV=CV) if ref is not None else None,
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


# -------------------------------------------------------------------------------------- individuals


def individual_out(session: Session, job_id: int, gen: int, index: int) -> IndividualOut:
    job = reads.get_job(session, job_id=job_id)
    ind = reads.get_individual(session, job_id=job_id, gen=gen, index=index)
    d = job.description
    onames, cnames = list(d.objective_names), list(d.constraint_names)
    f = None if ind.f is None else np.asarray(ind.f).reshape(-1)
    g = None if ind.g is None else np.asarray(ind.g).reshape(-1)
    done = ind.status != "pending" and f is not None
    metrics: dict[str, Any] = dict(ind.metrics or {})
    return IndividualOut(
        job_id=job_id,
        generation=gen,
        index=index,
        status=ind.status,  # type: ignore[arg-type]
        genome=None if ind.x is None else [float(v) for v in np.asarray(ind.x).reshape(-1)],
        genome_note=None if ind.x is not None else retention_note(job, gen),
        objectives=dict(zip(onames, map(float, f), strict=False)) if done else None,
        constraints=dict(zip(cnames, map(float, g), strict=False)) if done and g is not None else None,
        feasible=None if not done else (ind.status == "done" and bool(np.all(g <= 0.0))),
        metrics=metrics,
        error=ind.error,
        attempts=ind.attempts,
        dispatches=ind.dispatches,
        duration_s=ind.duration_s,
        worker=ind.worker,
    )


def members_out(
    session: Session, job: JobView, pop: reads.Population, metric_keys: list[str] | None = None
) -> MembersOut:
    """Every member with its evaluation; `metric_keys`: only these metrics (a cpg-gru rollout's
    metrics hold a 2 kB speed trace, 2.8 MB for a population of 1000; the table shows four numbers)."""
    d = job.description
    n = len(pop.F)
    origin = pop.origin.reshape(n, 2)
    evals = reads.evaluations_by_key(session, job_id=job.id, keys=origin)
    F, G, CV = pop.F.reshape(n, -1), pop.G.reshape(n, -1), pop.CV.reshape(-1)
    crowd = _floats(pop.crowding.reshape(-1))
    members = []
    for k in range(n):
        g, i = int(origin[k, 0]), int(origin[k, 1])
        ev = evals.get((g, i))
        members.append(MemberOut(
            position=k, generation=g, index=i, objectives=[float(v) for v in F[k]],
            constraints=[float(v) for v in G[k]], cv=float(CV[k]), rank=int(pop.rank.reshape(-1)[k]),
            crowding=crowd[k], status=ev.status if ev is not None else "done",
            metrics=_pick_metrics(ev.metrics, metric_keys) if ev is not None else {},
            duration_s=ev.duration_s if ev is not None else None, worker=ev.worker if ev is not None else None,
            attempts=ev.attempts if ev is not None else 0,
        ))
    return MembersOut(job_id=job.id, generation=pop.gen, objective_names=list(d.objective_names),
                      constraint_names=list(d.constraint_names), members=members)


# Evaluations of generations before the oldest one with a pending evaluation are final (committed:
# status, dispatches, worker and duration never change again), so their aggregates are kept per job
# and only newer rows are read per request: the dashboard's evaluations card on a 2000-generation
# job (2 million rows) then reads the last generation or two, not the whole table.
EVALUATION_SUMMARIES = hvmod.LRUCache(maxsize=256)


def _merge_workers(into: dict[Any, list[Any]], rows: list[reads.WorkerThroughput]) -> None:
    for w in rows:
        n, nf, busy, first, last = w.evaluations, w.failed, w.busy_s, w.first_at, w.last_at
        acc = into.setdefault(w.worker, [0, 0, 0.0, None, None])
        acc[0] += n
        acc[1] += nf
        acc[2] += busy
        acc[3] = first if acc[3] is None else (acc[3] if first is None else min(acc[3], first))
        acc[4] = last if acc[4] is None else (acc[4] if last is None else max(acc[4], last))


def _evaluation_summary(session: Session, job: JobView, cache_ns: str) -> dict[str, Any]:
    """The cached aggregates of the job's final evaluations, brought up to date: `upto` (generations
    <= upto are final), `counts`, `problems` (newest 200), `workers` (worker -> [n, failed, busy_s,
    first_at, last_at])."""
    key = ("evaluations", cache_ns, job.id, job.created_at)
    summary: dict[str, Any] = EVALUATION_SUMMARIES.get_or_compute(
        key, lambda: {"upto": 0, "counts": {}, "problems": [], "workers": {}, "lock": threading.Lock()})
    with summary["lock"]:
        lo, hi = summary["upto"], int(job.generations_done)
        if hi > lo:
            pending = reads.oldest_pending_gen(session, job_id=job.id, gen_lo=lo, gen_hi=hi)
            hi = hi if pending is None else pending - 1
        if hi > lo:
            for k, v in reads.evaluation_counts(session, job_id=job.id, gen_lo=lo, gen_hi=hi).items():
                summary["counts"][k] = summary["counts"].get(k, 0) + v
            new = [_problem_out(r) for r in reads.failed_evaluations(session, job_id=job.id, gen_lo=lo, gen_hi=hi)]
            summary["problems"] = (new + summary["problems"])[:200]
            rows = reads.worker_throughput(session, job_id=job.id, gen_lo=lo, gen_hi=hi)
            _merge_workers(summary["workers"], rows)
            summary["upto"] = hi
        return {"upto": summary["upto"], "counts": dict(summary["counts"]), "problems": list(summary["problems"]),
                "workers": {w: list(v) for w, v in summary["workers"].items()}}


def _problem_out(r: reads.ProblemEvaluation) -> FailedEvaluationOut:
    return FailedEvaluationOut(generation=r.gen, index=r.idx, status=r.status, attempts=r.attempts,
                               dispatches=r.dispatches, error=(r.error or "").splitlines()[0] if r.error else None,
                               worker=r.worker)


def _pick_metrics(metrics: dict[str, Any] | None, keys: list[str] | None) -> dict[str, Any]:
    m = dict(metrics or {})
    return m if keys is None else {k: m[k] for k in keys if k in m}


def evaluations_out(session: Session, job_id: int, cache_ns: str = "") -> EvaluationsOut:
    """Counts by status, problem evaluations (newest 200) and per-worker throughput over the whole
    job: the cached final part plus the rows of generations not final yet, read now."""
    job = reads.get_job(session, job_id=job_id)
    base = _evaluation_summary(session, job, cache_ns)
    upto = base["upto"]
    counts = base["counts"]
    for k, v in reads.evaluation_counts(session, job_id=job_id, gen_lo=upto).items():
        counts[k] = counts.get(k, 0) + v
    live = [_problem_out(r) for r in reads.failed_evaluations(session, job_id=job_id, gen_lo=upto)]
    problems = (live + base["problems"])[:200]
    merged = base["workers"]
    _merge_workers(merged, reads.worker_throughput(session, job_id=job_id, gen_lo=upto))
    workers = []
    for name in sorted(merged, key=lambda w: (w is None, w or "")):
        n, nf, busy, first, last = merged[name]
        span = (last - first) if isinstance(first, float) and isinstance(last, float) else 0.0
        workers.append(WorkerOut(worker=name, evaluations=int(n), failed=int(nf), busy_s=float(busy),
                                 evaluations_per_s=(n - 1) / span if span > 0 and n > 1 else None))
    return EvaluationsOut(job_id=job_id, counts={str(k): int(v) for k, v in counts.items()}, problems=problems,
                          workers=workers)
