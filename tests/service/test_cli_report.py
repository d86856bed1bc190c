"""`catgait report`: thesis Fig. 12/13 from a real (short) fixed-speed job's stored metrics."""

import csv
import os
import subprocess
import sys

import pytest
from PIL import Image

from service.jobs.spec import validate_job
from service.runner.runner import JobRunner
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory
from service.storage.migrate import upgrade
from tests.service.api.conftest import free_port, start_server
from tests.service.helpers import REPO
from workers.local import SerialEvaluator


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "service.cli", *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd, env={**os.environ, "PYTHONPATH": str(REPO)})


@pytest.fixture(scope="module")
def server(finished_job, tmp_path_factory):
    url, _, _ = finished_job
    s = start_server(["--db", url, "--evaluator", "serial"], cwd=tmp_path_factory.mktemp("report-srv"))
    yield s
    s.stop()


@pytest.fixture(scope="module")
def finished_job(tmp_path_factory):
    url = f"sqlite:///{tmp_path_factory.mktemp('report') / 'jobs.sqlite'}"
    upgrade(url)
    sessions = session_factory(get_engine(url))
    with sessions() as s:
        fixed = validate_job({"problem": "fixed-speed", "pop_size": 4, "generations": 2, "seed": 3,
                              "trial_seconds": 3.0, "seed_with_reference": True})
        job_id = repo.create_job(s, job=fixed).id
        zdt = validate_job({"problem": "zdt1", "pop_size": 4, "generations": 1, "seed": 1})
        zdt_id = repo.create_job(s, job=zdt).id
    runner = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=30, heartbeat_seconds=5)
    for jid in (job_id, zdt_id):
        assert runner.run_forever(job_id=jid)[0].outcome == "completed"
    return url, job_id, zdt_id


@pytest.mark.parametrize("source", ["server", "db"])
def test_report_plots_the_feasible_gaits(finished_job, server, source, tmp_path):
    url, job_id, _ = finished_job
    where = ["--server", server.url] if source == "server" else ["--db", url]
    r = run_cli("report", str(job_id), *where, "--out", str(tmp_path), cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "catgait.sqlite").exists()
    with open(tmp_path / "points.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert rows  # at least the seeded reference walk
    walk = min(rows, key=lambda row: abs(float(row["speed"]) - 0.3))
    assert float(walk["period"]) == pytest.approx(1.0, abs=0.05)  # the reference walk: one stride per second
    assert float(walk["stance_FL"]) + float(walk["swing_FL"]) == pytest.approx(float(walk["period"]))
    for name in ("phases.png", "stride.png", "front.png"):
        assert Image.open(tmp_path / name).size[0] > 400
    assert all(float(row["torque"]) > 0 for row in rows)  # the front's torque, drawn over the thesis's points


def test_report_refuses_other_problems_and_unknown_jobs(finished_job, server, tmp_path):
    url, _, zdt_id = finished_job
    for where in (["--db", url], ["--server", server.url]):
        for job, message in ((zdt_id, "fixed-speed"), (999, "999")):
            r = run_cli("report", str(job), *where, "--out", str(tmp_path))
            assert r.returncode == 2 and message in r.stderr and "Traceback" not in r.stderr, r.stderr
            assert len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_report_never_creates_a_database(tmp_path):
    """Run from a directory without a database: no server answers, and no catgait.sqlite appears."""
    dead = f"http://127.0.0.1:{free_port()}"
    r = run_cli("report", "1", "--server", dead, "--out", "out", cwd=tmp_path)
    assert r.returncode == 2 and "cannot reach" in r.stderr and "Traceback" not in r.stderr, r.stderr
    missing = tmp_path / "nowhere.sqlite"
    r = run_cli("report", "1", "--db", f"sqlite:///{missing}", "--out", "out", cwd=tmp_path)
    assert r.returncode == 2 and "no database" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == [], list(tmp_path.iterdir())


def test_report_on_a_database_behind_the_schema_says_how_to_upgrade(tmp_path):
    """A database an older catgait made: one line naming the revisions and `catgait db upgrade`, and
    the file is left as it was (a read never migrates)."""
    db = tmp_path / "old.sqlite"
    upgrade(f"sqlite:///{db}", "0006")
    before = db.read_bytes()
    r = run_cli("report", "1", "--db", f"sqlite:///{db}", "--out", "out", cwd=tmp_path)
    assert r.returncode == 2 and "catgait db upgrade" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert db.read_bytes() == before
