"""The evaluations card from the per-worker totals the commits store (SQLite and PostgreSQL): at
every stage of a job with failures, re-dispatches, evaluations without a worker or a duration, a
generation committed with a result missing and steady-state steps committed with offspring in
flight, it equals the card computed from every evaluation row."""

from __future__ import annotations

from sqlalchemy import select, text

from service.storage import reads
from service.storage import repository as repo
from service.storage.models import EvaluationWorkerRow
from tests.service.evaluation_jobs import OWNER, assert_card_exact, commit, new_job, offspring, results


def test_card_equals_its_definition_at_every_stage(sessions) -> None:  # type: ignore[no-untyped-def]
    n = 12
    with sessions() as s:
        job_id = new_job(s, n)
        assert_card_exact(s, job_id)
        for gen in (1, 2, 3):
            offspring(s, job_id, gen, n, twice=(5,) if gen == 2 else ())
            assert_card_exact(s, job_id)
            results(s, job_id, gen, range(n), failed=(1, 7) if gen != 3 else ())
            commit(s, job_id, gen, n)
            assert reads.get_job(s, job_id=job_id).evaluations_final_gen == gen
            assert_card_exact(s, job_id)
        # generation 4 committed with one result missing: not final, read row by row, and taken in
        # by the next commit once its result is there
        offspring(s, job_id, 4, n)
        results(s, job_id, 4, range(n - 1), failed=(0,))
        commit(s, job_id, 4, n)
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 3
        assert assert_card_exact(s, job_id)["counts"]["pending"] == 1
        results(s, job_id, 4, [n - 1])
        offspring(s, job_id, 5, n)
        results(s, job_id, 5, range(n))
        commit(s, job_id, 5, n)
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        assert_card_exact(s, job_id)
        # steady-state steps: step 6's and 7's offspring still in flight when 6 and 7 are committed
        offspring(s, job_id, 6, n, twice=(2, 3))
        results(s, job_id, 6, range(4), failed=(2,))
        commit(s, job_id, 6, n, in_flight={6})
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        assert_card_exact(s, job_id)
        offspring(s, job_id, 7, n)
        results(s, job_id, 7, range(n))
        results(s, job_id, 6, range(4, n - 1))
        commit(s, job_id, 7, n, in_flight={6})
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        assert_card_exact(s, job_id)
        results(s, job_id, 6, [n - 1])
        offspring(s, job_id, 8, n)
        commit(s, job_id, 8, n, in_flight={8})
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
        job_id = new_job(s, n)
        for gen in range(1, 9):
            offspring(s, job_id, gen, n, twice=tuple(range(0, n, 3)))
            results(s, job_id, gen, range(n), failed=tuple(range(1, n, 2)))
            commit(s, job_id, gen, n)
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
        job_id = new_job(s, 4)
        offspring(s, job_id, 1, 4)
        results(s, job_id, 1, range(4))
        commit(s, job_id, 1, 4)
        repo.release_job(s, job_id=job_id, owner=OWNER, status="completed")
        assert s.execute(select(EvaluationWorkerRow).where(EvaluationWorkerRow.job_id == job_id)).first()
        repo.delete_job(s, job_id=job_id)
        assert s.execute(select(EvaluationWorkerRow).where(EvaluationWorkerRow.job_id == job_id)).first() is None
