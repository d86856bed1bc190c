"""The thesis-sized database builder at toy size: every generation committed through the storage
layer, retention applied exactly as the runner applies it, rows readable by the API's reads."""

from __future__ import annotations

import numpy as np
import pytest
from sqlalchemy import func, select, update

from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory
from service.storage.models import ArchiveRow, EvaluationRow, FrontGenomeRow, GenerationRow, JobRow
from tests.benchmarks.loader import load

pytestmark = pytest.mark.timeout(120)



def _builder():  # type: ignore[no-untyped-def]
    return load("scripts/build_thesis_db.py")


def test_toy_thesis_db_has_the_runner_retention(db_url: str) -> None:
    job_id = _builder().build(db_url, generations=12, pop=8, keep_every_k=5, seed=2, budget_s=None)
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.status == "completed" and job.generations_done == 12 and job.evaluations_done == 96
        rows = s.execute(
            select(GenerationRow.gen, GenerationRow.state, GenerationRow.pop_x.is_not(None).label("px"),
                   GenerationRow.offspring_x.is_not(None).label("ox"))
            .where(GenerationRow.job_id == job_id).order_by(GenerationRow.gen)
        ).all()
        assert [r.gen for r in rows] == list(range(1, 13)) and {r.state for r in rows} == {"committed"}
        assert {r.gen for r in rows if r.px} == {1, 5, 10, 12}  # keyframes + the newest population
        assert {r.gen for r in rows if r.ox} == {1, 5, 10}
        n_done = s.execute(select(func.count()).where(EvaluationRow.job_id == job_id,
                                                      EvaluationRow.status == "done")).scalar_one()
        assert n_done == 96
        assert 0 < s.execute(select(func.count()).where(ArchiveRow.job_id == job_id)).scalar_one() <= 8
        latest = reads.load_latest_generation(s, job_id=job_id)
        assert latest is not None and latest.X.shape == (8, 2407)
        assert np.all(np.diff(latest.rank[np.argsort(latest.rank)]) >= 0)
        hist = reads.history(s, job_id=job_id)
        assert [h.gen for h in hist] == list(range(1, 13))
        assert [h.gen for h in reads.history(s, job_id=job_id, gens=[1, 7, 12])] == [1, 7, 12]


def test_individual_genomes_read_by_row_equal_the_stored_arrays(db_url: str) -> None:
    from service.storage.arrays import unpack

    job_id = _builder().build(db_url, generations=7, pop=6, keep_every_k=5, seed=4, budget_s=None)
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        rows = {r.gen: r for r in s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id))}
        for gen in (1, 5):  # keyframes: offspring kept
            X = unpack(rows[gen].offspring_x)
            for i in range(6):
                assert reads.get_individual(s, job_id=job_id, gen=gen, index=i).x.tobytes() == X[i].tobytes()
        pop_x, origin = unpack(rows[7].pop_x), unpack(rows[7].pop_origin)  # the newest population
        for k, (g, i) in enumerate(origin):
            assert reads.get_individual(s, job_id=job_id, gen=int(g), index=int(i)).x.tobytes() == pop_x[k].tobytes()
        lost = reads.get_individual(s, job_id=job_id, gen=6, index=0)  # pruned, unless archived or on a front
        archived = s.scalar(select(func.count()).where(ArchiveRow.job_id == job_id, ArchiveRow.gen == 6,
                                                       ArchiveRow.idx == 0))
        fronted = s.scalar(select(func.count()).where(FrontGenomeRow.job_id == job_id, FrontGenomeRow.gen == 6,
                                                      FrontGenomeRow.idx == 0))
        assert (lost.x is None) == (archived == 0 and fronted == 0)


def test_a_resumed_build_writes_what_an_uninterrupted_one_writes(db_url: str) -> None:
    """Stopped after generation 6 (as --budget-s or a kill would leave it) and resumed, the job's
    committed rows equal those of a build that never stopped, byte for byte."""
    b = _builder()
    whole = b.build(db_url, generations=11, pop=8, keep_every_k=5, seed=3, budget_s=None)
    part = b.build(db_url, generations=11, pop=8, keep_every_k=5, seed=3, budget_s=None, until=6)
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        assert reads.get_job(s, job_id=part).status == "paused" and reads.get_job(s, job_id=part).generations_done == 6
    assert b.build(db_url, generations=1, pop=4, keep_every_k=1, seed=0, budget_s=None, resume=part) == part

    def rows(job_id: int) -> tuple[list[tuple], list[tuple], list[tuple], list[tuple]]:
        cols = [c for c in GenerationRow.__table__.columns
                if c.name not in ("job_id", "created_at", "committed_at", "wall_s", "eval_s", "overhead_s")]
        with sessions() as s:
            gens = [tuple(r) for r in s.execute(select(*cols).where(GenerationRow.job_id == job_id)
                                                .order_by(GenerationRow.gen))]
            evs = [tuple(r) for r in s.execute(
                select(EvaluationRow.gen, EvaluationRow.idx, EvaluationRow.status, EvaluationRow.f, EvaluationRow.g,
                       EvaluationRow.metrics).where(EvaluationRow.job_id == job_id)
                .order_by(EvaluationRow.gen, EvaluationRow.idx))]
            arch = [tuple(r) for r in s.execute(
                select(ArchiveRow.gen, ArchiveRow.idx, ArchiveRow.x, ArchiveRow.f, ArchiveRow.added_in_gen)
                .where(ArchiveRow.job_id == job_id).order_by(ArchiveRow.gen, ArchiveRow.idx))]
            front = [tuple(r) for r in s.execute(
                select(FrontGenomeRow.gen, FrontGenomeRow.idx, FrontGenomeRow.x)
                .where(FrontGenomeRow.job_id == job_id).order_by(FrontGenomeRow.gen, FrontGenomeRow.idx))]
        return gens, evs, arch, front

    a, c = rows(whole), rows(part)
    assert len(a[0]) == 11 and len(a[1]) == 88
    for x, y in zip(a, c, strict=True):
        assert x == y
    with sessions() as s:
        assert reads.get_job(s, job_id=part).status == "completed"


def test_evaluations_summary_at_every_stage_equals_its_definition(db_url: str) -> None:
    """The API's evaluations summary (counts, problem evaluations, per-worker throughput), whose
    final generations' part is the totals the commits stored: at every stage of a growing job, with
    a pending generation holding a failure and a re-dispatch, it equals the summary computed from
    every evaluation row."""
    from service.api.views import evaluations_out
    from tests.service.evaluation_jobs import assert_card_exact

    b = _builder()
    job_id = b.build(db_url, generations=9, pop=6, keep_every_k=5, seed=8, budget_s=None, until=3)
    sessions = session_factory(get_engine(db_url))

    def same(stage: str) -> None:
        with sessions() as s:
            card = assert_card_exact(s, job_id)
        assert sum(card["counts"].values()) == sum(w["evaluations"] for w in card["workers"]) + card["counts"].get(
            "pending", 0), stage

    same("3 committed")
    b.build(db_url, generations=1, pop=4, keep_every_k=1, seed=0, budget_s=None, resume=job_id, until=5)
    same("5 committed")
    with sessions() as s:  # generation 6 in flight: two results stored (one failed), one dispatched twice
        owner = "evaluations-test"
        s.execute(update(JobRow).where(JobRow.id == job_id).values(status="queued", lease_owner=None,
                                                                     lease_expires_at=None))
        s.commit()
        assert repo.claim_job(s, owner=owner, lease_seconds=600, job_id=job_id) is not None
        gen_store.store_offspring(s, job_id=job_id, owner=owner, gen=6, x=np.zeros((6, 2407)), keep_genomes=False)
        gen_store.mark_dispatched(s, job_id=job_id, gen=6, indices=range(6))
        gen_store.mark_dispatched(s, job_id=job_id, gen=6, indices=[4])
        gen_store.store_evaluations(s, [
            {"job_id": job_id, "gen": 6, "index": 0, "f": [1.0, 2.0], "g": [0.0, 0.0, 0.0], "attempts": 1,
             "duration_s": 0.5, "worker": "node9:1"},
            {"job_id": job_id, "gen": 6, "index": 1, "f": [1e12, 1e12], "g": [1e12] * 3, "failed": True,
             "error": "GenomeError: x5 is not finite", "attempts": 3, "duration_s": 0.0, "worker": "node9:1"},
        ])
    same("6 in flight")
    with sessions() as s:
        ev = evaluations_out(s, job_id)
    assert ev.counts["pending"] == 4 and ev.counts["failed"] == 1
    assert [(p.generation, p.index) for p in ev.problems] == [(6, 1), (6, 4)]
    assert any(w.worker == "node9:1" and w.evaluations == 2 and w.failed == 1 for w in ev.workers)
