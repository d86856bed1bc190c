"""The evaluations card from the per-worker totals the commits store (SQLite and PostgreSQL): at
every stage of a job with failures, re-dispatches, evaluations without a worker or a duration, a
generation committed with a result missing and steady-state steps committed with offspring in
flight, it equals the card computed from every evaluation row."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from typing import Any

import numpy as np
from sqlalchemy import select, text

from service.api.views import evaluations_out
from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from service.storage.models import EvaluationRow, EvaluationWorkerRow

OWNER = "totals-test"


def _job(s, pop: int) -> int:  # type: ignore[no-untyped-def]
    spec = {"problem": "zdt1", "pop_size": pop, "generations": 50, "seed": 1, "problem_config": {"n_var": 3}}
    job_id = repo.create_job(s, job=validate_job(spec)).id
    assert repo.claim_job(s, owner=OWNER, lease_seconds=600, job_id=job_id) is not None
    return job_id


def _offspring(s, job_id: int, gen: int, n: int, twice: tuple[int, ...] = ()) -> None:  # type: ignore[no-untyped-def]
    gen_store.store_offspring(s, job_id=job_id, owner=OWNER, gen=gen, x=np.full((n, 3), gen / 100),
                              keep_genomes=False)
    gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=range(n))
    if twice:
        gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=twice)


def _results(s, job_id: int, gen: int, indices: Any, failed: tuple[int, ...] = ()) -> None:  # type: ignore[no-untyped-def]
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


def _commit(s, job_id: int, gen: int, n: int, in_flight: set[int] | None = None) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(gen)
    state = AlgorithmState(
        gen=gen, X=rng.random((n, 3)), F=rng.random((n, 2)), G=np.empty((n, 0)), CV=np.zeros((n, 1)),
        rank=np.arange(n, dtype=np.int64) % 2, crowding=np.r_[np.inf, rng.random(n - 1)],
        origin=np.column_stack([np.full(n, gen), np.arange(n)]).astype(np.int64),
        rng_state=rng.bit_generator.state, n_iter=gen + 1, n_eval=n * gen,
    )
    gen_store.commit_generation(s, job_id=job_id, owner=OWNER, state=state, keep_offspring_of=in_flight)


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


def test_card_equals_its_definition_at_every_stage(sessions) -> None:  # type: ignore[no-untyped-def]
    n = 12
    with sessions() as s:
        job_id = _job(s, n)
        assert_card_exact(s, job_id)
        for gen in (1, 2, 3):
            _offspring(s, job_id, gen, n, twice=(5,) if gen == 2 else ())
            assert_card_exact(s, job_id)
            _results(s, job_id, gen, range(n), failed=(1, 7) if gen != 3 else ())
            _commit(s, job_id, gen, n)
            assert reads.get_job(s, job_id=job_id).evaluations_final_gen == gen
            assert_card_exact(s, job_id)
        # generation 4 committed with one result missing: not final, read row by row, and taken in
        # by the next commit once its result is there
        _offspring(s, job_id, 4, n)
        _results(s, job_id, 4, range(n - 1), failed=(0,))
        _commit(s, job_id, 4, n)
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 3
        assert assert_card_exact(s, job_id)["counts"]["pending"] == 1
        _results(s, job_id, 4, [n - 1])
        _offspring(s, job_id, 5, n)
        _results(s, job_id, 5, range(n))
        _commit(s, job_id, 5, n)
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        assert_card_exact(s, job_id)
        # steady-state steps: step 6's and 7's offspring still in flight when 6 and 7 are committed
        _offspring(s, job_id, 6, n, twice=(2, 3))
        _results(s, job_id, 6, range(4), failed=(2,))
        _commit(s, job_id, 6, n, in_flight={6})
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        assert_card_exact(s, job_id)
        _offspring(s, job_id, 7, n)
        _results(s, job_id, 7, range(n))
        _results(s, job_id, 6, range(4, n - 1))
        _commit(s, job_id, 7, n, in_flight={6})
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        assert_card_exact(s, job_id)
        _results(s, job_id, 6, [n - 1])
        _offspring(s, job_id, 8, n)
        _commit(s, job_id, 8, n, in_flight={8})
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 7  # 6 and 7 final, 8 in flight
        card = assert_card_exact(s, job_id)
        assert card["counts"]["pending"] == n and any(w["worker"] is None for w in card["workers"])
        assert {(p["generation"], p["dispatches"]) for p in card["problems"]} >= {(6, 2), (2, 2), (4, 1)}
        totals = s.execute(select(EvaluationWorkerRow.evaluations).where(EvaluationWorkerRow.job_id == job_id))
        assert sum(totals.scalars()) == 7 * n


def test_the_newest_200_problem_evaluations_of_many(sessions) -> None:  # type: ignore[no-untyped-def]
    """More than 200 problem evaluations: the newest 200 in order (generation newest first, index
    ascending), the oldest of them cut inside a generation."""
    n = 40
    with sessions() as s:
        job_id = _job(s, n)
        for gen in range(1, 9):
            _offspring(s, job_id, gen, n, twice=tuple(range(0, n, 3)))
            _results(s, job_id, gen, range(n), failed=tuple(range(1, n, 2)))
            _commit(s, job_id, gen, n)
        card = assert_card_exact(s, job_id)
        assert len(card["problems"]) == 200 and card["problems"][-1]["generation"] == 1
        dialect = s.get_bind().dialect.name
        sql = ("SELECT gen FROM evaluations WHERE job_id = :job AND (status = 'failed' OR dispatches > 1) "
               "ORDER BY gen DESC LIMIT 1 OFFSET 199")
        if dialect == "sqlite":
            plan = " ".join(str(r[-1]) for r in s.execute(text("EXPLAIN QUERY PLAN " + sql), {"job": job_id}))
            assert "COVERING INDEX ix_evaluations_problems" in plan, plan
        else:  # the planner may prefer a scan of a table this small; it must be able to use the index
            s.execute(text("SET LOCAL enable_seqscan = off"))
            plan = " ".join(str(r[0]) for r in s.execute(text("EXPLAIN " + sql), {"job": job_id}))
            assert "ix_evaluations_problems" in plan, plan
        s.rollback()


def test_deleting_a_job_deletes_its_totals(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = _job(s, 4)
        _offspring(s, job_id, 1, 4)
        _results(s, job_id, 1, range(4))
        _commit(s, job_id, 1, 4)
        repo.release_job(s, job_id=job_id, owner=OWNER, status="completed")
        assert s.execute(select(EvaluationWorkerRow).where(EvaluationWorkerRow.job_id == job_id)).first()
        repo.delete_job(s, job_id=job_id)
        assert s.execute(select(EvaluationWorkerRow).where(EvaluationWorkerRow.job_id == job_id)).first() is None
