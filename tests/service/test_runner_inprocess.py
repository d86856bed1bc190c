"""The runner loop in-process: pause/resume exactly, cancel, failed evaluations, lost lease, and the
process-pool evaluator giving the serial result."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator, Sequence

import numpy as np
import pytest
from sqlalchemy import func, select, update

from service.jobs.spec import validate_job
from service.runner.runner import JobRunner, RunResult
from service.storage import reads
from service.storage import repository as repo
from service.storage.models import EvaluationRow, GenerationRow, JobRow
from tests.service.helpers import reference_run
from workers.base import EvalOutcome, EvalTask, EvaluatorUnavailable, ProblemSpec
from workers.local import ProcessPoolEvaluator, SerialEvaluator

pytestmark = pytest.mark.timeout(120)


def _spec(**kw):  # type: ignore[no-untyped-def]
    base = {"problem": "zdt1", "pop_size": 10, "generations": 5, "seed": 8, "problem_config": {"n_var": 5}}
    base.update(kw)
    return base


def _runner(sessions, evaluator=None, **kw) -> JobRunner:  # type: ignore[no-untyped-def]
    return JobRunner(
        sessions=sessions,
        evaluator=evaluator or SerialEvaluator(),
        lease_seconds=kw.pop("lease", 5.0),
        heartbeat_seconds=kw.pop("hb", 0.05),
        poll_seconds=0.05,
        **kw,
    )


def _in_thread(runner: JobRunner, job_id: int) -> tuple[threading.Thread, list[list[RunResult]]]:
    out: list[list[RunResult]] = []
    t = threading.Thread(target=lambda: out.append(runner.run_forever(job_id=job_id, once=True)))
    t.start()
    return t, out


def _stored(sessions, job_id: int, gen: int) -> int:  # type: ignore[no-untyped-def]
    with sessions() as s:
        return s.execute(
            select(func.count()).where(
                EvaluationRow.job_id == job_id, EvaluationRow.gen == gen, EvaluationRow.status != "pending"
            )
        ).scalar_one()


def _wait_for(pred, timeout: float = 30.0) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.005)


def _interrupt(  # type: ignore[no-untyped-def]
    sessions, spec: dict, action: str, *, gen: int, stored: int, outcome: str
) -> int:
    """Create the job, run it in a thread until `stored` results of generation `gen` are in, then
    `action` it: the runner must return with `outcome`. The job's id."""
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    t, out = _in_thread(_runner(sessions), job_id)
    _wait_for(lambda: _stored(sessions, job_id, gen) >= stored)
    with sessions() as s:
        repo.set_status(s, job_id=job_id, action=action)
    t.join(10)
    assert out[0][0].outcome == outcome
    return job_id


def test_pause_mid_generation_and_resume_exactly(sessions) -> None:  # type: ignore[no-untyped-def]
    spec = _spec(problem_config={"n_var": 5, "eval_delay": 0.02})
    job_id = _interrupt(sessions, spec, "pause", gen=3, stored=3, outcome="paused")
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.status == "paused" and job.lease_owner is None and job.generations_done == 2
        progress = reads.job_progress(s, job_id=job_id)
        assert progress.pending_generation == 3 and 3 <= progress.pending_done < 10
        repo.set_status(s, job_id=job_id, action="resume")
    assert _runner(sessions).run_forever(job_id=job_id)[0].outcome == "completed"
    ref = reference_run(spec)
    with sessions() as s:
        final = reads.load_latest_generation(s, job_id=job_id)
        assert final.X.tobytes() == ref[-1].X.tobytes() and final.F.tobytes() == ref[-1].F.tobytes()
        assert s.execute(select(func.max(EvaluationRow.dispatches)).where(EvaluationRow.job_id == job_id)).scalar() <= 2


def test_cancel_stops_between_evaluations(sessions) -> None:  # type: ignore[no-untyped-def]
    spec = _spec(problem_config={"n_var": 5, "eval_delay": 0.02})
    job_id = _interrupt(sessions, spec, "cancel", gen=1, stored=2, outcome="cancelled")
    assert _stored(sessions, job_id, 1) < 10
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.status == "cancelled" and job.lease_owner is None and job.finished_at is not None
        assert repo.claim_job(s, owner="x", lease_seconds=5) is None


class FlakyEvaluator:
    """A real evaluator (serial underneath) whose rollouts 'crash' for genomes with x0 < 0.3."""

    def __init__(self) -> None:
        self.inner = SerialEvaluator()

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        for task in tasks:
            if task.x[0] < 0.3:
                yield EvalOutcome(index=task.index, evaluation=None, error="SimulatorCrash: boom", attempts=2)
            else:
                yield from self.inner.evaluate(problem, [task])


def test_failed_evaluations_are_recorded_and_the_job_goes_on(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(_spec(generations=4))).id
    assert _runner(sessions, FlakyEvaluator()).run_forever(job_id=job_id)[0].outcome == "completed"
    with sessions() as s:
        failed = s.scalars(
            select(EvaluationRow).where(EvaluationRow.job_id == job_id, EvaluationRow.status == "failed")
        ).all()
        assert failed and all("SimulatorCrash" in r.error and r.attempts == 2 for r in failed)
        ind = reads.get_individual(s, job_id=job_id, gen=failed[0].gen, index=failed[0].idx)
        assert ind.f is not None and np.all(ind.f >= 1e12) and ind.metrics == {"failed": True}
        arch = reads.archive(s, job_id=job_id)
        assert not np.any(arch.F >= 1e12)  # failures never enter the Pareto archive
        assert reads.get_job(s, job_id=job_id).generations_done == 4


def test_runner_stops_when_its_lease_is_taken(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job = validate_job(_spec(generations=50, problem_config={"n_var": 5, "eval_delay": 0.01}))
        job_id = repo.create_job(s, job=job).id
    t, out = _in_thread(_runner(sessions), job_id)
    _wait_for(lambda: _stored(sessions, job_id, 2) >= 1)
    with sessions() as s:  # someone else owns the job now (as after an expiry + takeover)
        s.execute(update(JobRow).where(JobRow.id == job_id).values(lease_owner="thief"))
        s.commit()
        done_at_theft = reads.get_job(s, job_id=job_id).generations_done
    t.join(10)
    assert out[0][0].outcome == "lost"
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.lease_owner == "thief" and job.generations_done <= done_at_theft + 1


def test_pool_evaluator_gives_the_serial_result(sessions) -> None:  # type: ignore[no-untyped-def]
    spec = _spec(generations=4)
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    pool = ProcessPoolEvaluator(processes=2)
    try:
        assert _runner(sessions, pool).run_forever(job_id=job_id)[0].outcome == "completed"
    finally:
        pool.close()
    ref = reference_run(spec)
    with sessions() as s:
        final = reads.load_latest_generation(s, job_id=job_id)
    assert final.X.tobytes() == ref[-1].X.tobytes() and final.F.tobytes() == ref[-1].F.tobytes()


def test_fixed_speed_job_seeded_with_reference_resumes_exactly(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The real problem: a short fixed-speed run, stopped after generation 1 and resumed (SQLite)."""
    pytest.importorskip("catgait_core.problems.fixed_speed")
    from catgait_core.problems.registry import make_problem
    from service.storage.engine import get_engine, session_factory
    from service.storage.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'fs.sqlite'}"
    upgrade(url)
    sessions = session_factory(get_engine(url))
    spec = {
        "problem": "fixed-speed",
        "pop_size": 6,
        "generations": 2,
        "seed": 3,
        "trial_seconds": 0.4,
        "seed_with_reference": True,
    }
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
        assert reads.get_job(s, job_id=job_id).problem_description["config"]["seconds"] == 0.4
    runner = _runner(sessions, on_generation=lambda j, g: runner.stop())
    assert runner.run_forever(job_id=job_id, once=True)[0].outcome == "stopped"
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.generations_done == 1 and job.status == "queued" and job.lease_owner is None
    assert _runner(sessions).run_forever(job_id=job_id)[0].outcome == "completed"
    ref = reference_run(spec)
    problem = make_problem("fixed-speed", seconds=0.4)
    with sessions() as s:
        final = reads.load_latest_generation(s, job_id=job_id)
        first = reads.get_individual(s, job_id=job_id, gen=1, index=0)
    assert final.X.tobytes() == ref[-1].X.tobytes() and final.F.tobytes() == ref[-1].F.tobytes()
    assert first.x is not None and first.x.tobytes() == problem.seed_genomes()[0].tobytes()
    assert "mean_speed" in first.metrics and first.g is not None and first.g.shape == (problem.n_constr,)


def test_background_runner_thread_runs_queued_jobs(db_url: str) -> None:
    """What `catgait serve` uses: a runner thread from settings and an evaluator; stop() requeues."""
    from service.runner.background import start_runner_thread
    from service.settings import Settings
    from service.storage.engine import get_engine, session_factory

    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        quick = repo.create_job(s, job=validate_job(_spec(generations=2))).id
        slow_job = validate_job(_spec(generations=500, problem_config={"n_var": 5, "eval_delay": 0.01}))
        slow = repo.create_job(s, job=slow_job).id
    settings = Settings(db_url=db_url, poll_seconds=0.05, heartbeat_seconds=0.1, lease_seconds=5)
    thread = start_runner_thread(settings, SerialEvaluator())
    try:
        _wait_for(lambda: _stored(sessions, slow, 1) >= 1)
        with sessions() as s:
            assert reads.get_job(s, job_id=quick).status == "completed"
    finally:
        thread.stop(timeout=10)
    assert not thread.is_alive() and thread.error is None
    with sessions() as s:
        job = reads.get_job(s, job_id=slow)
        assert job.status == "queued" and job.lease_owner is None  # handed back for the next start


class _NoWorkers:
    """An evaluator whose workers cannot start (as RayEvaluator raises when no actor comes up)."""

    def __init__(self) -> None:
        self.calls = 0

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        self.calls += 1
        raise EvaluatorUnavailable("no evaluation worker could start")
        yield  # pragma: no cover - makes this a generator like the real evaluators


def test_unavailable_evaluator_requeues_the_job_instead_of_failing_it(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(_spec())).id
    stand_in = _NoWorkers()
    result = _runner(sessions, stand_in).run_forever(job_id=job_id, once=True)[0]
    assert result.outcome == "stopped" and stand_in.calls == 1
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.status == "queued" and job.lease_owner is None
    # once workers are back, the same job runs to the uninterrupted result
    assert _runner(sessions).run_forever(job_id=job_id)[0].outcome == "completed"
    with sessions() as s:
        final = reads.load_latest_generation(s, job_id=job_id)
    expected = reference_run(_spec())[-1]
    assert final.X.tobytes() == expected.X.tobytes() and final.F.tobytes() == expected.F.tobytes()


class _CountingReleases(SerialEvaluator):
    def __init__(self) -> None:
        super().__init__()
        self.releases = 0

    def release(self) -> None:
        self.releases += 1


def test_idle_runner_releases_its_workers_once_after_a_job(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(_spec(generations=2))).id
    ev = _CountingReleases()
    runner = _runner(sessions, ev)
    t = threading.Thread(target=runner.run_forever)
    t.start()
    try:
        _wait_for(lambda: ev.releases >= 1)
        with sessions() as s:
            assert reads.get_job(s, job_id=job_id).status == "completed"
        time.sleep(0.3)  # many idle polls later: still released only once
        assert ev.releases == 1
    finally:
        runner.stop()
        t.join(timeout=10)


@pytest.mark.timeout(600)
@pytest.mark.parametrize("push", [{}, {"speed_push": 0.5},
                                  {"speed_push": 0.5, "speed_push_keep": "cadence", "stride_push": 0.5}],
                         ids=["plain", "speed-push", "cadence-and-stride-push"])
def test_spread_seeded_windowed_fixed_speed_job_resumes_exactly(tmp_path, push) -> None:  # type: ignore[no-untyped-def]
    """Ladder seeds in a speed window, noisy copies filling gen 1, repaired (and speed-pushed)
    offspring: still bit-identical after a stop and a resume, and gen 1 holds the seeds first, then
    distinct noisy copies of them."""
    from catgait_core.problems.registry import make_problem
    from service.storage.engine import get_engine, session_factory
    from service.storage.migrate import upgrade

    url = f"sqlite:///{tmp_path / 'spread.sqlite'}"
    upgrade(url)
    sessions = session_factory(get_engine(url))
    config = {"seeds": "ladder", "speed_min": 0.4, "speed_max": 1.1, **push}
    spec = {"problem": "fixed-speed", "pop_size": 6, "generations": 2, "seed": 11, "trial_seconds": 0.2,
            "seed_with_reference": True, "seed_spread": 0.05, "crossover_prob": 0.9, "mutation_prob": 1.0,
            "problem_config": config}
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    runner = _runner(sessions, on_generation=lambda j, g: runner.stop())
    assert runner.run_forever(job_id=job_id, once=True)[0].outcome == "stopped"
    assert _runner(sessions).run_forever(job_id=job_id)[0].outcome == "completed"
    ref = reference_run(spec)
    problem = make_problem("fixed-speed", seconds=0.3, **config)
    seeds = problem.seed_genomes()
    with sessions() as s:
        final = reads.load_latest_generation(s, job_id=job_id)
        gen1 = np.stack([reads.get_individual(s, job_id=job_id, gen=1, index=i).x for i in range(6)])
    assert final.X.tobytes() == ref[-1].X.tobytes() and final.F.tobytes() == ref[-1].F.tobytes()
    assert gen1[: len(seeds)].tobytes() == seeds.tobytes()
    assert len(np.unique(gen1, axis=0)) == 6
    speed = gen1[:, problem.var_names.index("speed")]
    assert np.all((speed >= 0.4) & (speed <= 1.1))


class LeaseThiefEvaluator:
    """A real serial evaluator that hands the job to another owner just before the last result of
    generation 2: the runner then learns it only from that generation's commit (left running behind
    the ask of generation 3), as after a lease expiry and takeover at that instant."""

    def __init__(self, sessions, job_id: int) -> None:  # type: ignore[no-untyped-def]
        self.inner, self.sessions, self.job_id, self.calls = SerialEvaluator(), sessions, job_id, 0

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        self.calls += 1
        outcomes = list(self.inner.evaluate(problem, tasks))
        for i, outcome in enumerate(outcomes):
            if self.calls == 2 and i == len(outcomes) - 1:
                with self.sessions() as s:
                    s.execute(update(JobRow).where(JobRow.id == self.job_id).values(lease_owner="thief"))
                    s.commit()
            yield outcome


def test_a_commit_behind_the_ask_that_loses_the_lease_writes_nothing_after_it(sessions) -> None:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(_spec(generations=5))).id
    runner = _runner(sessions, LeaseThiefEvaluator(sessions, job_id), hb=4.0, lease=30.0)  # the heartbeat stays out
    assert runner.run_forever(job_id=job_id, once=True)[0].outcome == "lost"
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.lease_owner == "thief" and job.generations_done == 1
        later = s.execute(select(func.count()).where(EvaluationRow.job_id == job_id, EvaluationRow.gen > 2))
        assert later.scalar_one() == 0  # generation 3 was asked, but nothing of it reached the database
        gens = s.scalars(select(GenerationRow.gen).where(GenerationRow.job_id == job_id)).all()
        assert sorted(gens) == [1, 2]  # no offspring of generation 3 stored
        assert reads.load_latest_generation(s, job_id=job_id).gen == 1
