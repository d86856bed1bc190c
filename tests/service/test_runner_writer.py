"""The result writer's order (service/runner/writer.py), on SQLite and PostgreSQL: no result is
stored before the offspring it belongs to, results of other steps are not held up by an insert in
progress, a failed insert stops the writer, and the commit that counts offspring waits for them."""

from __future__ import annotations

import functools
import threading
import time
from collections.abc import Callable
from contextlib import closing

import numpy as np
import pytest
from sqlalchemy import Engine
from sqlalchemy.orm import Session

from service.jobs.spec import validate_job
from service.runner.ahead import _store_new
from service.runner.context import _CommitBehind
from service.runner.writer import ResultWriter, Written
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory

SPEC = {"problem": "zdt1", "pop_size": 4, "generations": 3, "seed": 1, "problem_config": {"n_var": 3}}
X = np.random.default_rng(5).random((4, 3))


@pytest.fixture
def engine(db_url: str) -> Engine:
    return get_engine(db_url)


def _job(engine: Engine) -> int:
    with session_factory(engine)() as s:
        job = repo.create_job(s, job=validate_job(SPEC))
        assert repo.claim_job(s, owner="A", lease_seconds=60) is not None
        gen_store.store_offspring(s, job_id=job.id, owner="A", gen=1, x=X, keep_genomes=True)
        gen_store.mark_dispatched(s, job_id=job.id, gen=1, indices=range(4))
        return job.id


def _result(job_id: int, gen: int, index: int) -> dict[str, object]:
    return {"job_id": job_id, "gen": gen, "index": index, "f": np.array([0.1 * index, 1.0]), "g": np.empty(0),
            "metrics": {"i": index}}


def _stored(engine: Engine, job_id: int, gen: int) -> set[int]:
    with session_factory(engine)() as s, repo.reading(s):
        return set(reads.load_results(s, job_id=job_id, gen=gen))


def _offspring_after(gate: threading.Event, job_id: int, gen: int) -> Callable[[Session], None]:
    def write(s: Session) -> None:
        assert gate.wait(30)
        gen_store.store_offspring(s, job_id=job_id, owner="A", gen=gen, x=X + gen, keep_genomes=True)

    return write


def _eventually(check: Callable[[], bool], seconds: float = 20.0) -> bool:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if check():
            return True
        time.sleep(0.05)
    return check()


def test_a_steps_results_wait_for_its_offspring_and_no_other_step_waits(engine: Engine) -> None:
    job_id = _job(engine)
    gate = threading.Event()
    with closing(ResultWriter(engine)) as w:
        w.before(2, _offspring_after(gate, job_id, 2), name="generation 2's offspring")
        w.call(functools.partial(gen_store.mark_dispatched, job_id=job_id, gen=2, indices=range(4)),
               name="generation 2's pending rows")
        w.put(**_result(job_id, 2, 0))
        w.put(**_result(job_id, 1, 0))
        w.put(**_result(job_id, 1, 1))
        assert _eventually(lambda: _stored(engine, job_id, 1) == {0, 1})  # not held up by step 2's insert
        time.sleep(0.3)
        assert _stored(engine, job_id, 2) == set()  # its offspring are not committed yet
        with session_factory(engine)() as s, repo.reading(s):
            assert reads.last_stored_generation(s, job_id=job_id) == 1
        gate.set()
        assert w.flush() == []
        assert _stored(engine, job_id, 2) == {0}
        with session_factory(engine)() as s, repo.reading(s):
            assert reads.last_stored_generation(s, job_id=job_id) == 2


def test_a_failed_offspring_insert_stores_none_of_its_results_and_stops_the_writer(engine: Engine) -> None:
    job_id = _job(engine)

    def fails(s: Session) -> None:
        raise RuntimeError("disk full")

    with closing(ResultWriter(engine)) as w:
        done = w.before(2, fails, name="generation 2's offspring")
        with pytest.raises(RuntimeError, match="disk full"):
            done.wait(30)
        w.put(**_result(job_id, 2, 0))
        with pytest.raises(RuntimeError, match="disk full"):
            w.flush()
        with pytest.raises(RuntimeError, match="disk full"):
            w.put(**_result(job_id, 1, 0))
    assert _stored(engine, job_id, 2) == set()


def test_offspring_stored_by_another_runner_meanwhile_mean_the_lease_is_lost(engine: Engine) -> None:
    job_id = _job(engine)
    with session_factory(engine)() as s:
        gen_store.store_offspring(s, job_id=job_id, owner="A", gen=2, x=X + 1, keep_genomes=True)
        _store_new(s, job_id=job_id, owner="A", gen=2, x=X + 1, keep_genomes=True)  # the same bits: fine
        with pytest.raises(repo.LeaseLost):
            _store_new(s, job_id=job_id, owner="A", gen=2, x=X + 2, keep_genomes=True)


def test_a_commit_behind_starts_only_once_what_it_counts_is_written(engine: Engine) -> None:
    gate, order = threading.Event(), []

    def offspring(s: Session) -> None:
        assert gate.wait(30)
        order.append("offspring")

    written = Written(offspring, "generation 3's offspring")
    threading.Thread(target=written.run_on, args=(engine,), daemon=True).start()
    commit = _CommitBehind(session_factory(engine), 2, lambda s: order.append("commit"), written)
    time.sleep(0.3)
    assert order == []
    gate.set()
    assert commit.wait() == 2
    assert order == ["offspring", "commit"]

