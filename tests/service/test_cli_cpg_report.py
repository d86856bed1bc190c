"""`catgait report` on a real cpg-gru job: Fig. 16 for the seeded initialised genome and the best member.

The job is queued by `scripts/cpg_optimise.py` (first population spread around the shipped initialised
genome) and run by a serial `catgait run-job`, both real subprocesses on a real SQLite database.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from catgait_core.cpg import anchors
from catgait_core.cpg import genome as cg
from service.cli import main
from service.jobs.spec import validate_job
from tests.service.helpers import REPO, catgait_cmd

pytestmark = pytest.mark.timeout(300)


def test_report_draws_fig16_for_the_initialised_and_the_best_member(tmp_path: Path, capsys) -> None:
    from service.storage import reads
    from service.storage.engine import dispose_engines, get_engine, session_factory

    x, pm = anchors.initialised()
    genome = tmp_path / "init.json"
    genome.write_text(json.dumps({**cg.to_dict(x), "period_model": pm}))
    db = f"sqlite:///{tmp_path / 'cpg.sqlite'}"
    queued = subprocess.run([sys.executable, "scripts/cpg_optimise.py", str(genome), "--db", db, "--pop", "4",
                             "--generations", "2", "--profile", "0.3:0.3:0.5"],
                            capture_output=True, text=True, cwd=str(REPO), timeout=120)
    assert queued.returncode == 0, queued.stderr
    job_id = int(queued.stdout.strip())
    ran = subprocess.run(catgait_cmd("run-job", "--db", db, "--job", str(job_id)), capture_output=True, text=True,
                         cwd=str(REPO), timeout=240)
    assert ran.returncode == 0, ran.stderr
    out = tmp_path / "report"
    assert main(["report", str(job_id), "--db", db, "--out", str(out)]) == 0
    assert (out / "fig16.png").stat().st_size > 10_000
    initial, best = json.loads((out / "fig16.json").read_text())
    with session_factory(get_engine(db))() as s:
        seed = reads.get_individual(s, job_id=job_id, gen=1, index=0)
        first = reads.get_population(s, job_id=job_id, gen=1)
        last = reads.get_population(s, job_id=job_id)
    dispose_engines()
    # the seed is the initialised genome itself, and its panel is its own stored rollout
    np.testing.assert_array_equal(seed.x, x)
    assert initial["achieved"] == seed.metrics["speed_trace"]["achieved"]
    assert initial["speed_error"] == seed.f[1]
    assert initial["gait"]["duty"]["FL"] == seed.metrics["duty_FL"]  # the gait panel's data, as stored
    # the best panel is the lowest speed error among the latest feasible members, and NSGA-II's elitism
    # never loses the lowest feasible error of the first generation
    feasible = last.CV.reshape(-1) <= 0
    assert feasible.any() and best["feasible"]
    assert best["speed_error"] == pytest.approx(last.F[feasible, 1].min(), abs=0.0)
    assert best["speed_error"] <= first.F[first.CV.reshape(-1) <= 0, 1].min()
    printed = capsys.readouterr().out
    assert f"job {job_id}: initialised" in printed and "best optimised" in printed


def test_report_on_an_unseeded_cpg_job_is_a_one_line_error(tmp_path: Path, capsys) -> None:
    from service.storage import repository as repo
    from service.storage.engine import dispose_engines, get_engine, session_factory
    from service.storage.migrate import upgrade

    db = f"sqlite:///{tmp_path / 'cpg.sqlite'}"
    upgrade(db)
    with session_factory(get_engine(db))() as s:
        job_id = repo.create_job(s, job=validate_job({"problem": "cpg-gru", "pop_size": 4, "generations": 1,
                                          "trial_seconds": 0.2})).id
    dispose_engines()
    capsys.readouterr()
    assert main(["report", str(job_id), "--db", db, "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seeded with an initialised genome" in err[0], err
