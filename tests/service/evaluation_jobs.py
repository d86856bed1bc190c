"""Jobs written through the storage layer as the runner writes them, with failed, re-dispatched,
worker-less and duration-less evaluations, and the evaluations card's definition over every
evaluation row, for the tests of the stored per-worker totals (and of their migration)."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

import numpy as np
from sqlalchemy import select

from service.api.views import evaluations_out
from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.storage import generations as gen_store
from service.storage import repository as repo
from service.storage.models import EvaluationRow

OWNER = "totals-test"


def new_job(s, pop: int) -> int:  # type: ignore[no-untyped-def]
    spec = {"problem": "zdt1", "pop_size": pop, "generations": 50, "seed": 1, "problem_config": {"n_var": 3}}
    job_id = repo.create_job(s, job=validate_job(spec)).id
    assert repo.claim_job(s, owner=OWNER, lease_seconds=600, job_id=job_id) is not None
    return job_id


def offspring(s, job_id: int, gen: int, n: int, twice: tuple[int, ...] = ()) -> None:  # type: ignore[no-untyped-def]
    gen_store.store_offspring(s, job_id=job_id, owner=OWNER, gen=gen, x=np.full((n, 3), gen / 100),
                              keep_genomes=False)
    gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=range(n))
    if twice:
        gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=twice)


def results(s, job_id: int, gen: int, indices: Any, failed: tuple[int, ...] = ()) -> None:  # type: ignore[no-untyped-def]
    items = []
    for i in indices:
        bad = i in failed
        items.append({
            "job_id": job_id, "gen": gen, "index": i, "f": [1e12, 1e12] if bad else [i / 7, gen / 3], "g": [],
            "failed": bad, "error": "GenomeError: x1 is not finite\nTraceback ..." if bad else None,
            "attempts": 3 if bad else 1, "duration_s": None if i % 5 == 4 else 0.1 * (i + 1) + gen / 3,
            "worker": None if i % 4 == 3 else f"node{i % 3}:{1000 + gen % 2}",
        })
    assert set(gen_store.store_evaluations(s, items)) == {"stored"}


def commit(s, job_id: int, gen: int, n: int, in_flight: set[int] | None = None) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(gen)
    state = AlgorithmState(
        gen=gen, X=rng.random((n, 3)), F=rng.random((n, 2)), G=np.empty((n, 0)), CV=np.zeros((n, 1)),
        rank=np.arange(n, dtype=np.int64) % 2, crowding=np.r_[np.inf, rng.random(n - 1)],
        origin=np.column_stack([np.full(n, gen), np.arange(n)]).astype(np.int64),
        rng_state=rng.bit_generator.state, n_iter=gen + 1, n_eval=n * gen,
    )
    gen_store.commit_generation(s, job_id=job_id, owner=OWNER, state=state, keep_offspring_of=in_flight)


def committed_job(s, pop: int, generations: int) -> int:  # type: ignore[no-untyped-def]
    """A new job with `generations` generations stored, evaluated and committed."""
    job_id = new_job(s, pop)
    for gen in range(1, generations + 1):
        offspring(s, job_id, gen, pop)
        results(s, job_id, gen, range(pop))
        commit(s, job_id, gen, pop)
    return job_id


def from_every_row(s, job_id: int) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """The card's definition, over every evaluation row of the job (what the card once computed)."""
    e = EvaluationRow
    rows = s.execute(select(e.gen, e.idx, e.status, e.attempts, e.dispatches, e.error, e.worker, e.duration_s,
                            e.finished_at).where(e.job_id == job_id)).all()
    problems = sorted((r for r in rows if r.status == "failed" or r.dispatches > 1), key=lambda r: (-r.gen, r.idx))
    by_worker: dict[Any, list[Any]] = defaultdict(list)
    for r in rows:
        if r.status != "pending":
            by_worker[r.worker].append(r)
    workers = []
    for w in sorted(by_worker, key=lambda w: (w is None, w or "")):
        rs = by_worker[w]
        first, last = min(r.finished_at for r in rs), max(r.finished_at for r in rs)
        workers.append({"worker": w, "evaluations": len(rs), "failed": sum(r.status == "failed" for r in rs),
                        "busy_s": math.fsum(r.duration_s or 0.0 for r in rs),
                        "evaluations_per_s": (len(rs) - 1) / (last - first) if last > first and len(rs) > 1 else None})
    return {
        "job_id": job_id, "counts": dict(Counter(r.status for r in rows)),
        "problems": [{"generation": r.gen, "index": r.idx, "status": r.status, "attempts": r.attempts,
                      "dispatches": r.dispatches, "error": r.error.splitlines()[0] if r.error else None,
                      "worker": r.worker} for r in problems[:200]],
        "workers": workers,
    }


def assert_card_exact(s, job_id: int) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """The card equals its definition: every field exactly, busy seconds up to summation order."""
    got = evaluations_out(s, job_id).model_dump()
    want = from_every_row(s, job_id)
    busy = [(g.pop("busy_s"), w.pop("busy_s")) for g, w in zip(got["workers"], want["workers"], strict=False)]
    assert got == want
    assert all(math.isclose(a, b, rel_tol=1e-12) for a, b in busy), busy
    return got


