"""A `cpg-gru` job end to end: submitted through the REST API with its 2407-gene initialised genome, run
by `catgait run-job --evaluator ray` against a real 2-node Ray cluster, SIGKILLed mid-generation,
restarted, and finished with exactly the populations of an uninterrupted serial in-memory run."""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from catgait_core import genome as fixed_genome
from catgait_core.cpg import init
from catgait_core.reference import reference_params
from service.main import create_app
from service.settings import Settings
from service.storage import reads
from service.storage.engine import dispose_engines, get_engine, session_factory
from service.storage.migrate import upgrade
from service.storage.models import EvaluationRow
from service.storage.reads import job_progress
from tests.service.helpers import reference_run, sigkill, start_runner
from tests.workers.helpers import local_cluster

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]  # hang guard: minutes on 2 busy cores

LEASE = ["--lease-seconds", "1.5", "--heartbeat-seconds", "0.3", "--poll-seconds", "0.1"]


def cpg_spec() -> dict:
    """A small job around a quickly initialised genome (20 epochs on 2 s: it falls, but it is real)."""
    slow = replace(reference_params(), speed=0.6)
    fast = replace(slow, speed=0.9, stride_length=0.4, duty=np.full(4, 0.7))
    result = init.initialise(fixed_genome.encode(slow), fixed_genome.encode(fast), init.InitConfig(2.0, max_epochs=20))
    return {
        "problem": "cpg-gru",
        "pop_size": 6,
        "generations": 2,
        "seed": 7_2407,
        "seed_with_reference": True,  # gen 1 holds problem.seed_genomes(): the genome and 2 perturbed copies
        "keep_every_k": 1,
        "trial_seconds": 0.6,
        "problem_config": {
            "speed_start": 0.6,
            "speed_end": 0.9,
            "period_model": {"speeds": list(result.period_model.speeds), "periods": list(result.period_model.periods)},
            "init_genome": [float(v) for v in result.genome],
            "seed_count": 3,
            "seed_spread": 0.002,
        },
    }


def _progress(sessions, job_id: int):  # type: ignore[no-untyped-def]
    with sessions() as s:
        return job_progress(s, job_id=job_id)


def test_cpg_gru_job_on_ray_resumes_after_sigkill(tmp_path: Path) -> None:
    spec = cpg_spec()
    body = json.dumps(spec).encode()
    assert len(body) < Settings().max_body_bytes / 10  # ~50 KB of genome in a 1 MiB limit
    db_url = f"sqlite:///{tmp_path / 'catgait.sqlite'}"
    upgrade(db_url)
    with TestClient(create_app(Settings(db_url=db_url))) as client:
        r = client.post("/api/jobs", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 201, r.text
        job_id = r.json()["id"]
    sessions = session_factory(get_engine(db_url))
    ref = reference_run(spec)  # uninterrupted, SerialEvaluator-equivalent (problem.evaluate in this process)
    init_genome = np.asarray(spec["problem_config"]["init_genome"])
    assert any(np.array_equal(x, init_genome) for x in reference_run({**spec, "generations": 1})[0].X)

    log = tmp_path / "runner.out"
    with local_cluster(worker_nodes=2) as cluster:
        ray_args = ["--evaluator", "ray", "--ray-address", cluster.cluster.address, "-v", *LEASE]
        proc = start_runner(db_url, job_id, *ray_args, log_path=log)
        deadline = time.monotonic() + 600  # hang guard: actors import PyTorch, slow on busy cores
        while True:  # kill once gen 1 is committed and some of gen 2 is stored but not all
            p = _progress(sessions, job_id)
            if p.generations_done == 1 and 0 < p.pending_done < p.pending_total:
                break
            assert p.job.status != "completed", "the job finished before it could be killed"
            assert proc.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, f"no progress: {p}\n{log.read_text()[-3000:]}"
            time.sleep(0.02)
        first_pid = proc.pid
        sigkill(proc)
        killed = _progress(sessions, job_id)
        assert killed.job.status != "completed" and killed.generations_done == 1
        proc = start_runner(db_url, job_id, *ray_args, log_path=log)
        assert proc.wait(timeout=600) == 0, log.read_text()[-3000:]

    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.status == "completed" and job.generations_done == 2 and job.claims == 2
        final = reads.load_latest_generation(s, job_id=job_id)
        assert final is not None and final.X.shape == (6, 2407)
        assert final.X.tobytes() == ref[-1].X.tobytes()
        assert final.F.tobytes() == ref[-1].F.tobytes()
        assert final.n_eval == ref[-1].n_eval
        rows = s.execute(select(EvaluationRow.gen, EvaluationRow.worker).where(EvaluationRow.job_id == job_id)).all()
    # generation 1 ran on the worker nodes' actors, not in the runner process (whether the actor that
    # started second got any of it is a race, not asserted)
    gen1_pids = {int(w.rsplit(":", 1)[1]) for g, w in rows if g == 1}
    assert 1 <= len(gen1_pids) <= 2 and first_pid not in gen1_pids, rows
    assert len(rows) == ref[-1].n_eval
    dispose_engines()
