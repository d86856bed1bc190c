"""The storage contract (docs/storage.md), one suite run on SQLite and on PostgreSQL."""

from __future__ import annotations

import json
import threading
import time

import numpy as np
import pytest
from sqlalchemy import select, text, update

from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from service.storage.arrays import unpack
from service.storage.models import EvaluationRow, GenerationRow, JobRow

SPEC = {"problem": "zdt1", "pop_size": 8, "generations": 3, "seed": 1, "problem_config": {"n_var": 4}}


def _state(gen: int, n: int = 8, n_var: int = 4) -> AlgorithmState:
    rng = np.random.default_rng(gen)
    return AlgorithmState(
        gen=gen,
        X=rng.random((n, n_var)),
        F=rng.random((n, 2)),
        G=np.empty((n, 0)),
        CV=np.zeros((n, 1)),
        rank=np.arange(n, dtype=np.int64) % 3,
        crowding=np.r_[np.inf, rng.random(n - 2), np.inf],
        origin=np.column_stack([np.full(n, gen), np.arange(n)]).astype(np.int64),
        rng_state=np.random.default_rng(gen).bit_generator.state,
        n_iter=gen + 1,
        n_eval=n * gen,
    )


def _claimed(s, owner: str = "A", lease: float = 30.0) -> int:  # type: ignore[no-untyped-def]
    job = repo.create_job(s, job=validate_job(SPEC))
    assert repo.claim_job(s, owner=owner, lease_seconds=lease) is not None
    return job.id


def test_sqlite_runs_wal_with_busy_timeout(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from service.storage.engine import create_db_engine

    engine = create_db_engine(f"sqlite:///{tmp_path / 'wal.sqlite'}")
    try:
        with engine.connect() as conn:
            assert conn.execute(text("PRAGMA journal_mode")).scalar_one() == "wal"
            assert conn.execute(text("PRAGMA busy_timeout")).scalar_one() == 30000
            assert conn.execute(text("PRAGMA synchronous")).scalar_one() == 1  # NORMAL
    finally:
        engine.dispose()


def test_create_list_get_job_records_spec_and_problem(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        a = repo.create_job(s, job=validate_job(SPEC), name="first")
        b = repo.create_job(s, job=validate_job({**SPEC, "seed": 2}))
        assert [j.id for j in reads.list_jobs(s)] == [b.id, a.id]
        assert [j.id for j in reads.list_jobs(s, status="queued", limit=1)] == [b.id]
        got = reads.get_job(s, job_id=a.id)
        assert got.status == "queued" and got.name == "first"
        assert got.job_spec.crossover_prob == 0.3 and got.job_spec.mutation_prob == 0.1
        assert got.problem_description["var_names"] == ["x0", "x1", "x2", "x3"]
        assert abs(got.created_at - time.time()) < 60
        with pytest.raises(repo.JobNotFound):
            reads.get_job(s, job_id=9999)


def test_job_search_is_a_case_insensitive_substring_with_wildcards_taken_literally(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        ids = {name: repo.create_job(s, job=validate_job(SPEC), name=name).id
               for name in ("Short Walk", "100% done", "a_b", "axb", None)}
        found = {q: [j.id for j in reads.list_jobs(s, q=q)] for q in ("short WALK", "0%", "a_b", "ZDT1", "/")}
        counts = {q: reads.count_jobs(s, q=q) for q in found}
    assert found["short WALK"] == [ids["Short Walk"]]
    assert found["0%"] == [ids["100% done"]]  # not "0 and anything"
    assert found["a_b"] == [ids["a_b"]]  # `_` is not "any one character": axb is not found
    assert sorted(found["ZDT1"]) == sorted(ids.values())  # the problem's name is searched too
    assert found["/"] == []  # the escape character itself matches only itself
    assert counts == {q: len(v) for q, v in found.items()}


def test_claim_is_exclusive_and_lease_uses_database_clock(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(SPEC)).id
        claimed = repo.claim_job(s, owner="A", lease_seconds=30)
        assert claimed is not None and claimed.lease_owner == "A" and claimed.status == "running"
        now = repo.db_now(s)
        assert claimed.lease_expires_at == pytest.approx(now + 30, abs=2)
        assert repo.claim_job(s, owner="B", lease_seconds=30) is None
        assert repo.renew_lease(s, job_id=job_id, owner="B", lease_seconds=30) is None
        # expire the lease in the database's terms: B may now take it, and A's renewals fail
        s.execute(update(JobRow).where(JobRow.id == job_id).values(lease_expires_at=now - 1))
        s.commit()
        taken = repo.claim_job(s, owner="B", lease_seconds=30)
        assert taken is not None and taken.lease_owner == "B" and taken.claims == 2
        assert repo.renew_lease(s, job_id=job_id, owner="A", lease_seconds=30) is None
        before = reads.get_job(s, job_id=job_id).lease_expires_at
        time.sleep(0.05)
        assert repo.renew_lease(s, job_id=job_id, owner="B", lease_seconds=30) == "running"
        job = reads.get_job(s, job_id=job_id)
        assert job.lease_expires_at > before
        assert job.heartbeat_at == pytest.approx(repo.db_now(s), abs=2)


def test_concurrent_claims_have_exactly_one_winner(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        repo.create_job(s, job=validate_job(SPEC))
    winners: list[str] = []
    barrier = threading.Barrier(6)

    def claim(name: str) -> None:
        with sessions() as s:
            barrier.wait()
            if repo.claim_job(s, owner=name, lease_seconds=30) is not None:
                winners.append(name)

    threads = [threading.Thread(target=claim, args=(f"r{i}",)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(winners) == 1


def test_status_transitions(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = _claimed(s)
        assert repo.set_status(s, job_id=job_id, action="pause").status == "paused"
        assert repo.set_status(s, job_id=job_id, action="pause").status == "paused"  # idempotent
        assert repo.claim_job(s, owner="B", lease_seconds=30) is None  # paused jobs are not claimable
        assert repo.renew_lease(s, job_id=job_id, owner="A", lease_seconds=30) == "paused"
        assert repo.release_job(s, job_id=job_id, owner="A")
        assert reads.get_job(s, job_id=job_id).status == "paused"  # release keeps a pause
        assert repo.set_status(s, job_id=job_id, action="resume").status == "queued"
        assert repo.set_status(s, job_id=job_id, action="cancel").status == "cancelled"
        with pytest.raises(repo.IllegalTransition, match=f"cannot resume job {job_id}: it is cancelled"):
            repo.set_status(s, job_id=job_id, action="resume")
        with pytest.raises(ValueError, match="unknown action"):
            repo.set_status(s, job_id=job_id, action="explode")
        other = _claimed(s, owner="C")
        assert repo.release_job(s, job_id=other, owner="C", status="completed")
        with pytest.raises(repo.IllegalTransition, match="it is completed"):
            repo.set_status(s, job_id=other, action="pause")


def test_offspring_are_stored_once_and_fenced_by_the_lease(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = _claimed(s)
        x = np.random.default_rng(0).random((8, 4))
        with pytest.raises(repo.LeaseLost):
            gen_store.store_offspring(s, job_id=job_id, owner="B", gen=1, x=x, keep_genomes=True)
        got = gen_store.store_offspring(s, job_id=job_id, owner="A", gen=1, x=x, keep_genomes=True)
        assert got.tobytes() == x.tobytes()
        again = gen_store.store_offspring(s, job_id=job_id, owner="A", gen=1, x=x + 1, keep_genomes=True)
        assert again.tobytes() == x.tobytes()  # the first stored offspring are authoritative


def test_evaluation_results_are_idempotent(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = _claimed(s)
        gen_store.store_offspring(s, job_id=job_id, owner="A", gen=1, x=np.zeros((8, 4)), keep_genomes=True)
        gen_store.mark_dispatched(s, job_id=job_id, gen=1, indices=range(8))
        f, g = np.array([0.1, 0.2]), np.empty(0)
        kw = dict(job_id=job_id, gen=1, index=3, g=g, metrics={"speed": 1.5}, worker="w1")
        assert gen_store.store_evaluation(s, f=f, **kw) == "stored"
        assert gen_store.store_evaluation(s, f=f.copy(), **kw) == "duplicate"
        assert gen_store.store_evaluation(s, f=f + 1e-9, **kw) == "conflict"
        assert gen_store.store_evaluation(s, f=f, failed=True, error="boom", **kw) == "conflict"
        gen_store.mark_dispatched(s, job_id=job_id, gen=1, indices=[3, 4])
        res = reads.load_results(s, job_id=job_id, gen=1)
        assert list(res) == [3] and res[3].f.tobytes() == f.tobytes()
        row = s.get(EvaluationRow, (job_id, 1, 3))
        assert row.dispatches == 1 and row.metrics == {"speed": 1.5} and row.status == "done"
        assert s.get(EvaluationRow, (job_id, 1, 4)).dispatches == 2
        stored = gen_store.store_evaluation(s, job_id=job_id, gen=1, index=5, f=f, g=g, failed=True, error="E")
        assert stored == "stored"
        assert reads.load_results(s, job_id=job_id, gen=1)[5].status == "failed"


def test_a_batch_of_results_stores_what_one_by_one_stores(sessions) -> None:  # type: ignore[no-untyped-def]
    """`store_evaluations` (one statement for the batch on PostgreSQL) writes the rows, metrics text
    included, that `store_evaluation` writes one at a time; a batch with a stored result in it falls
    back to exact verdicts."""
    def items(job_id: int) -> list[dict]:  # type: ignore[type-arg]
        return [
            {"job_id": job_id, "gen": 1, "index": i, "f": np.array([0.1 * i, 2.0]), "g": np.empty(0),
             "failed": i == 2,
             "metrics": None if i == 3 else {"speed": 1.5, "trace": [0.5, None], "fell": i == 1, "n": 2**70 * (i == 5)},
             "error": "boom" if i == 2 else None, "attempts": 1 + i % 2, "duration_s": None if i == 4 else 0.25 * i,
             "worker": f"w{i}"}
            for i in range(6)
        ]

    cols = "idx, status, f, g, CAST(metrics AS TEXT), error, attempts, duration_s, worker, dispatches"
    rows = {}
    with sessions() as s:
        for batched in (False, True):
            job_id = _claimed(s)
            gen_store.store_offspring(s, job_id=job_id, owner="A", gen=1, x=np.zeros((6, 4)), keep_genomes=True)
            gen_store.mark_dispatched(s, job_id=job_id, gen=1, indices=range(6))
            if batched:
                assert gen_store.store_evaluations(s, items(job_id)) == ["stored"] * 6
            else:
                assert [gen_store.store_evaluation(s, **it) for it in items(job_id)] == ["stored"] * 6
            rows[batched] = [tuple(r) for r in s.execute(
                text(f"SELECT {cols} FROM evaluations WHERE job_id = :j ORDER BY idx"), {"j": job_id})]
            assert all(r[0] for r in s.execute(
                text("SELECT finished_at IS NOT NULL FROM evaluations WHERE job_id = :j"), {"j": job_id}))
        assert rows[True] == rows[False]
        assert json.loads(rows[True][5][4]) == {"speed": 1.5, "trace": [0.5, None], "fell": False, "n": 2**70}
        again = items(job_id)[:3]
        again[1] = dict(again[1], f=again[1]["f"] + 1)
        assert gen_store.store_evaluations(s, again) == ["duplicate", "conflict", "duplicate"]
        gen_store.mark_dispatched(s, job_id=job_id, gen=1, indices=[])  # nothing to mark: no statement


def test_commit_generation_is_fenced_atomic_and_final(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = _claimed(s)
        st = _state(1)
        gen_store.store_offspring(s, job_id=job_id, owner="A", gen=1, x=st.X, keep_genomes=True)
        with pytest.raises(repo.LeaseLost):
            gen_store.commit_generation(s, job_id=job_id, owner="B", state=st)
        assert reads.load_latest_generation(s, job_id=job_id) is None
        gen_store.commit_generation(s, job_id=job_id, owner="A", state=st, wall_s=1.0, eval_s=0.9)
        with pytest.raises(repo.LeaseLost):  # a committed generation is never committed again
            gen_store.commit_generation(s, job_id=job_id, owner="A", state=_state(1))
        back = reads.load_latest_generation(s, job_id=job_id)
        assert back is not None
        for name in ("X", "F", "G", "CV", "rank", "crowding", "origin"):
            a, b = getattr(back, name), getattr(st, name)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), name
        assert back.rng_state == st.rng_state  # PCG64's 128-bit integers survive exactly
        assert np.isinf(back.crowding[0])
        assert (back.n_iter, back.n_eval) == (2, 8)
        job = reads.get_job(s, job_id=job_id)
        assert job.generations_done == 1 and job.evaluations_done == 8
        row = s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id)).one()
        assert row.overhead_s == pytest.approx(0.1)
        # the fence's first statement failed for B: nothing of a half-commit is visible
        st2 = _state(2)
        gen_store.store_offspring(s, job_id=job_id, owner="A", gen=2, x=st2.X, keep_genomes=False)
        s.execute(update(JobRow).where(JobRow.id == job_id).values(lease_expires_at=repo.db_now(s) - 1))
        s.commit()
        with pytest.raises(repo.LeaseLost):
            gen_store.commit_generation(s, job_id=job_id, owner="A", state=st2)
        assert reads.load_latest_generation(s, job_id=job_id).gen == 1
        assert unpack(s.get(GenerationRow, (job_id, 2), populate_existing=True).offspring_x) is not None


def test_result_batches_are_planned_with_their_own_values(pg_db_url: str) -> None:
    """PostgreSQL may keep one generic plan of a prepared statement once psycopg prepares it (after 5
    executions). For the batch UPDATE, planned on statistics of a nearly empty table, that plan scans
    every pending row per result; the result connection plans each batch with its values instead."""
    from sqlalchemy.orm import Session

    from service.storage.engine import get_engine

    engine = get_engine(pg_db_url)
    with Session(engine) as s:
        job_id = _claimed(s)
        gen_store.store_offspring(s, job_id=job_id, owner="A", gen=1, x=np.zeros((1000, 2)), keep_genomes=True)
        gen_store.mark_dispatched(s, job_id=job_id, gen=1, indices=range(1000))
        s.execute(text("UPDATE evaluations SET status = 'done'"))
        s.commit()
        s.execute(text("ANALYZE evaluations"))  # statistics of the first generation, all stored
        s.commit()
        for gen in (2, 3):
            gen_store.store_offspring(s, job_id=job_id, owner="A", gen=gen, x=np.zeros((1600, 2)), keep_genomes=False)
            gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=range(1600))

    def plans(gen: int, configure: bool) -> tuple[int, int]:
        engine.dispose()  # a new server session: prepared statements and their plans are per session
        with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
            if configure:
                gen_store.configure_result_connection(conn)
            with Session(bind=conn) as session:
                for b in range(16):  # psycopg prepares at the 6th; PostgreSQL weighs a generic plan from the 6th on
                    items = [{"job_id": job_id, "gen": gen, "index": 100 * b + i, "f": np.zeros(2), "g": np.empty(0)}
                             for i in range(100)]
                    assert gen_store.store_evaluations(session, items) == ["stored"] * 100
                generic, custom = conn.exec_driver_sql(
                    "SELECT sum(generic_plans), sum(custom_plans) FROM pg_prepared_statements "
                    "WHERE starts_with(statement, 'UPDATE evaluations AS e')").one()
                return int(generic or 0), int(custom or 0)

    assert plans(2, configure=False)[0] > 0  # the trap: a generic plan is used
    generic, custom = plans(3, configure=True)
    assert generic == 0 and custom == 11
