"""The schema exists only through Alembic: upgrade empty and *old* databases, keep their data, and
match the ORM models at head."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect, text

from service.jobs.spec import SpecError, validate_job
from service.runner.runner import JobRunner
from service.storage import reads
from service.storage import repository as repo
from service.storage.arrays import pack
from service.storage.engine import create_db_engine, dispose_engines, get_engine, session_factory
from service.storage.migrate import (
    SchemaNotCurrent,
    current_revision,
    downgrade,
    ensure_current,
    head_revision,
    upgrade,
)
from service.storage.models import Base
from tests.service import evaluation_jobs as ev_jobs
from tests.service.helpers import REPO, catgait_cmd
from workers.local import SerialEvaluator


def test_upgrade_empty_database_matches_models(blank_db_url: str) -> None:
    engine = create_db_engine(blank_db_url)
    try:
        with pytest.raises(SchemaNotCurrent, match="catgait db upgrade"):
            ensure_current(engine)
        upgrade(blank_db_url)
        assert current_revision(engine) == head_revision() == "0007"
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
        assert diff == [], diff
        ensure_current(engine)
    finally:
        engine.dispose()


def test_upgrade_old_database_keeps_data_and_resumes(blank_db_url: str) -> None:
    """A 0001 database with a job stopped mid-run: after the upgrade the runner finishes it."""
    upgrade(blank_db_url, "0001")
    spec = {"problem": "zdt1", "pop_size": 8, "generations": 3, "seed": 4, "problem_config": {"n_var": 4}}
    engine = create_db_engine(blank_db_url)
    with engine.begin() as conn:
        assert "archive" not in inspect(conn).get_table_names()
        conn.execute(
            text(
                "INSERT INTO jobs (name, problem, spec, problem_description, status, created_at, "
                "generations_done, evaluations_done) VALUES ('old', 'zdt1', :spec, :desc, 'queued', 1.0, 0, 0)"
            ),
            {
                "spec": json.dumps(spec),
                "desc": json.dumps({"xl": [0] * 4, "objective_names": ["f1", "f2"], "constraint_names": []}),
            },
        )
        conn.execute(
            text(
                "INSERT INTO generations (job_id, gen, state, n_offspring, offspring_x, keep_genomes, created_at) "
                "VALUES (1, 1, 'pending', 2, :x, :keep, 2.0)"
            ),
            {"x": pack(np.zeros((2, 4))), "keep": True},
        )
        conn.execute(text("DELETE FROM generations"))  # offspring from an older run are discarded below
    engine.dispose()
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    with sessions() as s:
        job = reads.get_job(s, job_id=1)
        assert job.claims == 0 and job.name == "old"
    JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=10, heartbeat_seconds=1).run_forever(
        job_id=1
    )
    with sessions() as s:
        assert reads.get_job(s, job_id=1).status == "completed"
        assert len(reads.archive(s, job_id=1).keys) > 0  # the 0002 table is in use


# a job spec exactly as the code before migration 0004 stored it (`JobSpec.model_dump(mode="json")`), with
# the trial length given the second way it used to accept
OLD_SPEC = {
    "problem": "fixed-speed", "pop_size": 4, "generations": 2, "seed": 5, "crossover_prob": 0.3,
    "mutation_prob": 0.1, "trial_seconds": None, "seed_with_reference": True, "seed_spread": 0.0,
    "problem_config": {"seconds": 0.4}, "keep_every_k": 50, "archive_size": None, "steady_batch": None,
}


def test_old_trial_length_spelling_is_rewritten_and_the_job_runs_as_before(blank_db_url: str) -> None:
    """A 0003 database holding a job whose trial length is `problem_config.seconds`: after the upgrade
    its spec reads with `trial_seconds`, and it runs to the very populations of the same job submitted
    today with `trial_seconds`."""
    with pytest.raises(SpecError, match="problem_config.seconds"):
        validate_job(OLD_SPEC)  # today's rules refuse the old spelling: the rows must be rewritten
    today = validate_job({**OLD_SPEC, "trial_seconds": 0.4, "problem_config": {}})
    upgrade(blank_db_url, "0003")
    engine = create_db_engine(blank_db_url)
    with engine.begin() as conn:
        conn.execute(
            text(
                "INSERT INTO jobs (name, problem, spec, problem_description, status, created_at, "
                "generations_done, evaluations_done, claims) VALUES ('old', 'fixed-speed', :spec, :desc, 'queued', "
                "1.0, 0, 0, 0)"
            ),
            {"spec": json.dumps(OLD_SPEC), "desc": json.dumps(today.description.stored())},
        )
    engine.dispose()
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    with sessions() as s:
        old_id = 1
        spec = reads.get_job(s, job_id=old_id).job_spec
        assert spec == today.spec and spec.trial_seconds == 0.4 and "seconds" not in spec.problem_config
        new_id = repo.create_job(s, job=today).id
    runner = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=10, heartbeat_seconds=1)
    for job_id in (old_id, new_id):
        assert runner.run_forever(job_id=job_id)[0].outcome == "completed"
    with sessions() as s:
        old, new = (reads.get_population(s, job_id=j, gen=2) for j in (old_id, new_id))
        assert old.F.tobytes() == new.F.tobytes() and old.G.tobytes() == new.G.tobytes()


def test_evaluation_totals_are_backfilled_from_an_old_database(blank_db_url: str) -> None:
    """A 0004 database (made by downgrading one holding a job: failures, re-dispatches, worker-less
    evaluations, a generation committed with a result missing, one in flight) gets, on upgrade, the
    per-worker totals and final generation the commits would have stored, and the same card."""
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    n = 10
    with sessions() as s:
        job_id = ev_jobs.new_job(s, n)
        for gen in (1, 2, 3):
            ev_jobs.offspring(s, job_id, gen, n, twice=(4,) if gen == 2 else ())
            ev_jobs.results(s, job_id, gen, range(n), failed=(3,) if gen == 1 else ())
            ev_jobs.commit(s, job_id, gen, n)
        ev_jobs.offspring(s, job_id, 4, n)
        ev_jobs.results(s, job_id, 4, range(n - 1))
        ev_jobs.commit(s, job_id, 4, n)  # one result missing: generation 4 is not final
        ev_jobs.results(s, job_id, 4, [n - 1])  # ... until it arrives, after the commit
        ev_jobs.offspring(s, job_id, 5, n)
        ev_jobs.results(s, job_id, 5, range(3))
        card = ev_jobs.assert_card_exact(s, job_id)
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 3
    dispose_engines()
    downgrade(blank_db_url, "0004")
    engine = create_db_engine(blank_db_url)
    with engine.connect() as conn:
        assert "evaluation_workers" not in inspect(conn).get_table_names()
        assert "evaluations_final_gen" not in {c["name"] for c in inspect(conn).get_columns("jobs")}
        assert conn.execute(text("SELECT count(*) FROM evaluations")).scalar_one() == 5 * n  # nothing lost
    engine.dispose()
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    with sessions() as s:
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 4  # generation 4 is complete by now
        assert ev_jobs.assert_card_exact(s, job_id) == card
        ev_jobs.results(s, job_id, 5, range(3, n))
        ev_jobs.commit(s, job_id, 5, n)
        assert reads.get_job(s, job_id=job_id).evaluations_final_gen == 5
        ev_jobs.assert_card_exact(s, job_id)


def test_generations_rebuilt_with_genomes_last_keep_every_value(blank_db_url: str) -> None:
    """Revision 0006 (SQLite: the genome blobs become the last columns of `generations`) keeps every
    stored value, and the job goes on afterwards. (The job is written by today's code and taken back
    to 0005, whose generations today's rows do not fit.)"""
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    n = 6
    with sessions() as s:
        job_id = ev_jobs.committed_job(s, n, 2)
        ev_jobs.offspring(s, job_id, 3, n)
    dispose_engines()
    downgrade(blank_db_url, "0005")
    everything = "SELECT * FROM generations ORDER BY job_id, gen"

    def rows() -> list[dict]:
        with create_db_engine(blank_db_url).connect() as conn:
            return [dict(r._mapping) for r in conn.execute(text(everything))]

    before = rows()
    assert any(r["offspring_x"] is not None for r in before) and any(r["pop_x"] is not None for r in before)
    dispose_engines()
    upgrade(blank_db_url, "0006")
    assert rows() == before
    dispose_engines()
    upgrade(blank_db_url)
    engine = create_db_engine(blank_db_url)
    with engine.connect() as conn:
        names = [c["name"] for c in inspect(conn).get_columns("generations")]
    engine.dispose()
    if blank_db_url.startswith("sqlite"):
        assert names[-2:] == ["offspring_x", "pop_x"] and names[:2] == ["job_id", "gen"]
    sessions = session_factory(get_engine(blank_db_url))
    with sessions() as s:
        ev_jobs.results(s, job_id, 3, range(n))
        ev_jobs.commit(s, job_id, 3, n)
        assert reads.get_job(s, job_id=job_id).generations_done == 3
        assert len(reads.history(s, job_id=job_id)) == 3
        ev_jobs.assert_card_exact(s, job_id)


def test_downgrade_and_upgrade_again(blank_db_url: str) -> None:
    upgrade(blank_db_url)
    downgrade(blank_db_url, "0001")
    engine = create_db_engine(blank_db_url)
    try:
        assert current_revision(engine) == "0001"
        with engine.connect() as conn:
            assert "archive" not in inspect(conn).get_table_names()
        upgrade(blank_db_url)
        assert current_revision(engine) == "0007"
    finally:
        engine.dispose()


def test_downgrade_to_the_first_revision_keeps_every_job_and_its_rows(blank_db_url: str) -> None:
    """Dropping a column on SQLite copies the table; with foreign keys on, dropping the old `jobs` copy
    would cascade into every job's generations and evaluations. A downgrade loses only what the older
    schema has no place for."""
    upgrade(blank_db_url)
    sessions = session_factory(get_engine(blank_db_url))
    n = 5
    with sessions() as s:
        ev_jobs.committed_job(s, n, 2)
    dispose_engines()
    counts = ("SELECT (SELECT count(*) FROM jobs), (SELECT count(*) FROM generations), "
              "(SELECT count(*) FROM evaluations)")
    engine = create_db_engine(blank_db_url)
    with engine.connect() as conn:
        before = tuple(conn.execute(text(counts)).one())
    engine.dispose()
    assert before == (1, 2, 2 * n)
    downgrade(blank_db_url, "0001")
    engine = create_db_engine(blank_db_url)
    try:
        with engine.connect() as conn:
            assert tuple(conn.execute(text(counts)).one()) == before
            if blank_db_url.startswith("sqlite"):
                assert conn.execute(text("PRAGMA foreign_keys")).scalar_one() == 1  # back on for the app
                assert conn.execute(text("PRAGMA foreign_key_check")).all() == []
        upgrade(blank_db_url)
        with engine.connect() as conn:
            assert tuple(conn.execute(text(counts)).one()) == before
    finally:
        engine.dispose()


def test_cli_db_upgrade_works_from_any_directory(tmp_path) -> None:  # type: ignore[no-untyped-def]
    url = f"sqlite:///{tmp_path / 'cli.sqlite'}"
    out = subprocess.run(catgait_cmd("db", "upgrade", "--db", url), cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    cur = subprocess.run(catgait_cmd("db", "current", "--db", url), cwd="/", capture_output=True, text=True)
    assert "current 0007 head 0007" in cur.stdout
    bad = subprocess.run(catgait_cmd("db", "upgrade", "--db", "mysql://x/y"), cwd=REPO, capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "db upgrade failed" in bad.stderr
