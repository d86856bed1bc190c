"""Steady-state mode: results applied in batches as they arrive, resumed bit for bit.

In process (SQLite and PostgreSQL): a steady-state job run by the real runner equals the in-memory
replay of its own recorded application order, and with the serial evaluator (results in submission
order) the in-memory run needs no record at all. With real processes: `catgait run-job` SIGKILLed
at random moments and restarted ends with every committed step's population identical to an
uninterrupted in-memory run, and no result stored before a kill is evaluated again."""

from __future__ import annotations

import hashlib
import random
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select

from catgait_core.problems.registry import make_problem
from service.jobs.spec import SpecError, validate_job
from service.jobs.state import AlgorithmState
from service.runner.runner import JobRunner
from service.runner.steady import asked_ahead, bookkeeping, replay
from service.storage import reads
from service.storage import repository as repo
from service.storage.arrays import rng_state_from_json, unpack
from service.storage.engine import get_engine, session_factory
from service.storage.models import EvaluationRow, GenerationRow
from tests.service.helpers import read_eval_log, sigkill, start_runner
from workers.local import SerialEvaluator

pytestmark = pytest.mark.timeout(180)


def _spec(**kw):  # type: ignore[no-untyped-def]
    base = {
        "problem": "zdt1", "pop_size": 10, "generations": 9, "seed": 31, "steady_batch": 3,
        "keep_every_k": 4, "problem_config": {"n_var": 5},
    }
    base.update(kw)
    return base


def _scorer(spec_data):  # type: ignore[no-untyped-def]
    spec = validate_job(spec_data).spec
    config = {k: v for k, v in spec.problem_kwargs().items() if k not in ("eval_delay", "eval_log")}
    problem = make_problem(spec.problem, **config)

    def evaluate(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ev = problem.evaluate(x)
        return ev.objectives, ev.constraints

    return spec, problem, evaluate


def _committed(sessions, job_id: int) -> list[GenerationRow]:  # type: ignore[no-untyped-def]
    with sessions() as s:
        return list(
            s.scalars(
                select(GenerationRow)
                .where(GenerationRow.job_id == job_id, GenerationRow.state == "committed")
                .order_by(GenerationRow.gen)
            )
        )


def _assert_equal_run(rows: list[GenerationRow], ref: list) -> None:  # type: ignore[type-arg]
    assert [r.gen for r in rows] == [st.gen for st in ref]
    for r, st in zip(rows, ref, strict=True):  # every step's survivors, not just the last
        assert unpack(r.pop_f).tobytes() == st.F.tobytes(), f"step {r.gen}: F differs"
        assert unpack(r.pop_rank).tobytes() == st.rank.tobytes(), f"step {r.gen}: rank differs"
        assert unpack(r.pop_origin).tobytes() == st.origin.tobytes(), f"step {r.gen}: origin differs"
        assert r.n_eval == st.n_eval


def test_spec_validates_steady_batch() -> None:
    with pytest.raises(Exception, match="steady_batch"):
        validate_job(_spec(steady_batch=11))
    with pytest.raises(Exception, match="steady_batch"):
        validate_job(_spec(steady_batch=0))


def test_spec_validates_ask_ahead() -> None:
    assert validate_job(_spec()).spec.ask_ahead == 0  # off unless asked for
    for bad in (2, -1, "soon", 0.5):
        with pytest.raises(SpecError, match="^ask_ahead:"):
            validate_job(_spec(ask_ahead=bad))
    with pytest.raises(SpecError, match="^ask_ahead: needs steady_batch"):
        validate_job({k: v for k, v in _spec(ask_ahead=1).items() if k != "steady_batch"})


def test_spec_validates_steady_inflight() -> None:
    spec = validate_job(_spec()).spec
    assert spec.steady_inflight is None and spec.in_flight == spec.pop_size  # the population by default
    assert validate_job(_spec(steady_inflight=40)).spec.in_flight == 40
    for bad, words in ((2, "at least steady_batch"), (0, "steady_inflight"), ("many", "steady_inflight")):
        with pytest.raises(SpecError, match=words):
            validate_job(_spec(steady_inflight=bad))
    with pytest.raises(SpecError, match="^steady_inflight: needs steady_batch"):
        validate_job({k: v for k, v in _spec(steady_inflight=20).items() if k != "steady_batch"})


@pytest.mark.parametrize(("ask_ahead", "inflight"), [(0, None), (1, None), (0, 17), (1, 17)])
def test_serial_steady_run_equals_in_memory_runs(sessions, ask_ahead: int, inflight: int | None) -> None:  # type: ignore[no-untyped-def]
    data = _spec(ask_ahead=1) if ask_ahead else _spec()
    if inflight is not None:  # more in flight than the population: offspring of older survivors
        data["steady_inflight"] = inflight
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(data)).id
    runner = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=5, heartbeat_seconds=0.2)
    (res,) = runner.run_forever(job_id=job_id, once=True)
    assert res.outcome == "completed", res.error
    spec, problem, evaluate = _scorer(data)
    rows = _committed(sessions, job_id)
    recorded = [bookkeeping_of(r)[0] for r in rows[1:]]
    assert all(len(a) == 3 for a in recorded)
    applied_keys = [k for a in recorded for k in a]
    assert len(set(applied_keys)) == len(applied_keys), "a result was applied twice"
    _assert_equal_run(rows, replay(spec, problem, evaluate, recorded))  # the record reproduces the run
    _assert_equal_run(rows, replay(spec, problem, evaluate))  # and serial order needs no record
    final = rows[-1]
    assert unpack(final.pop_x).tobytes() == replay(spec, problem, evaluate)[-1].X.tobytes()
    # the lagged ask is recorded with each step after the first, and is a different algorithm
    aheads = [asked_ahead(state_of(r)) for r in rows]
    if not ask_ahead:
        assert set(aheads) == {None}
    else:  # each commit but the first and last names the next step's offspring, stored before it
        assert aheads[0] is None and aheads[-1] is None
        assert aheads[1:-1] == [r.n_offspring for r in rows[2:]]
    if ask_ahead or inflight is not None:  # a different algorithm from the plain steady state
        other = replay(validate_job(_spec()).spec, problem, evaluate)
        assert unpack(final.pop_x).tobytes() != other[-1].X.tobytes()
    if inflight is not None:  # the first step asked the whole in-flight set (and the next step's, ahead)
        assert rows[1].n_offspring == inflight
        assert len(bookkeeping_of(rows[1])[1]) == inflight - 3 + (aheads[1] or 0)
    # every applied result is a stored evaluation, and only applied or still in flight ones exist
    _, inflight = bookkeeping_of(final)
    with sessions() as s:
        stored = {(g, i) for g, i in s.execute(select(EvaluationRow.gen, EvaluationRow.idx).where(
            EvaluationRow.job_id == job_id, EvaluationRow.gen > 1, EvaluationRow.status == "done"))}
        # retention: genomes pruned except keyframes; the newest population kept
        kept = {r.gen for r in s.scalars(select(GenerationRow).where(
            GenerationRow.job_id == job_id, GenerationRow.offspring_x.is_not(None)))}
    assert set(applied_keys) <= stored <= set(applied_keys) | set(inflight)
    assert kept <= {1, 4, 8}


def test_ask_ahead_paused_mid_step_resumes_to_the_serial_run(sessions) -> None:  # type: ignore[no-untyped-def]
    """A pause lands while a step is evaluated, its offspring asked ahead and the last commit behind
    it: the run stops with what it committed, and resumed it ends where the uninterrupted run does."""
    data = _spec(ask_ahead=1, problem_config={"n_var": 5, "eval_delay": 0.01})
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(data)).id
    runner = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=5, heartbeat_seconds=0.05)
    out: list = []  # type: ignore[type-arg]
    t = threading.Thread(target=lambda: out.append(runner.run_forever(job_id=job_id, once=True)))
    t.start()
    deadline = time.monotonic() + 30
    while _progress(sessions, job_id)[1] < 4:
        assert time.monotonic() < deadline and t.is_alive(), "no progress"
        time.sleep(0.002)
    with sessions() as s:
        repo.set_status(s, job_id=job_id, action="pause")
    t.join(30)
    assert out[0][0].outcome == "paused"
    status, done, _ = _progress(sessions, job_id)
    assert status == "paused" and 4 <= done < 9
    with sessions() as s:
        repo.set_status(s, job_id=job_id, action="resume")
    assert runner.run_forever(job_id=job_id, once=True)[0].outcome == "completed"
    spec, problem, evaluate = _scorer(data)
    _assert_equal_run(_committed(sessions, job_id), replay(spec, problem, evaluate))


def state_of(row: GenerationRow) -> AlgorithmState:
    """The bookkeeping part of a committed row's state (what resume reads of it)."""
    return AlgorithmState(gen=row.gen, X=np.empty(0), F=np.empty(0), G=np.empty(0), CV=np.empty(0),
                          rank=np.empty(0), crowding=np.empty(0), origin=np.empty(0),
                          rng_state=rng_state_from_json(row.rng_state), n_iter=0, n_eval=0)


def bookkeeping_of(row: GenerationRow):  # type: ignore[no-untyped-def]
    return bookkeeping(state_of(row))


LEASE = ["--lease-seconds", "1.2", "--heartbeat-seconds", "0.2", "--poll-seconds", "0.1"]


def _progress(sessions, job_id: int) -> tuple[str, int, int]:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        done = s.execute(
            select(func.count()).where(EvaluationRow.job_id == job_id, EvaluationRow.status != "pending")
        ).scalar_one()
        return job.status, job.generations_done, done


@pytest.mark.slow
@pytest.mark.parametrize(("ask_ahead", "inflight"), [(0, None), (1, None), (1, 21)])
def test_sigkill_resume_is_bit_identical(db_url: str, tmp_path: Path, ask_ahead: int, inflight: int | None) -> None:
    log = tmp_path / "evals.log"
    data = _spec(pop_size=12, generations=10, steady_batch=4, keep_every_k=1,
                 problem_config={"n_var": 6, "eval_delay": 0.02, "eval_log": str(log)})
    if ask_ahead:  # offspring bred one step early: killed between any two of its writes, same populations
        data["ask_ahead"] = 1
    if inflight is not None:  # more in flight than the population
        data["steady_inflight"] = inflight
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(data)).id
    rnd = random.Random(11)
    kills: list[tuple[float, set]] = []
    for _ in range(5):
        status, gens, done = _progress(sessions, job_id)
        if status == "completed":
            break
        proc = start_runner(db_url, job_id, *LEASE, log_path=tmp_path / "runner.out")
        deadline = time.monotonic() + 30
        while _progress(sessions, job_id)[2] <= done and proc.poll() is None:
            assert time.monotonic() < deadline, "runner made no progress"
            time.sleep(0.005)
        time.sleep(rnd.uniform(0.0, 0.5))
        if proc.poll() is not None:  # it finished the job before the kill came: a clean end, no kill
            assert proc.returncode == 0, (tmp_path / "runner.out").read_text()[-2000:]
            break
        sigkill(proc)
        with sessions() as s:
            stored = {(g, i) for g, i in s.execute(select(EvaluationRow.gen, EvaluationRow.idx).where(
                EvaluationRow.job_id == job_id, EvaluationRow.status != "pending"))}
        kills.append((time.time(), stored))
    proc = start_runner(db_url, job_id, *LEASE, log_path=tmp_path / "runner.out")
    assert proc.wait(timeout=90) == 0, (tmp_path / "runner.out").read_text()[-2000:]
    assert len(kills) >= 1  # how many kills land before the job ends depends on the machine's speed
    spec, problem, evaluate = _scorer(data)
    rows = _committed(sessions, job_id)
    assert rows[-1].gen == 10
    _assert_equal_run(rows, replay(spec, problem, evaluate))  # = the uninterrupted serial run
    # no evaluation whose result was stored at a kill ran again after it (keyframes keep every genome)
    with sessions() as s:
        offspring = {g: unpack(x) for g, x in s.execute(select(GenerationRow.gen, GenerationRow.offspring_x).where(
            GenerationRow.job_id == job_id))}
    digest = {(g, i): hashlib.sha1(x.tobytes()).hexdigest()[:16] for g, X in offspring.items() for i, x in enumerate(X)}
    runs = read_eval_log(log)
    for killed_at, stored in kills:
        done_before = {digest[k] for k in stored}
        assert not [h for _, t, h in runs if t > killed_at and h in done_before]
