"""Two runners on one PostgreSQL: never both on the same job; when the owner is SIGKILLed the other
takes the job over once the lease (shortened here) expires, and the result is still bit-identical."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from service.jobs.spec import validate_job
from service.storage import reads
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory
from tests.service.helpers import read_eval_log, reference_run, sigkill, start_runner

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.timeout(180)]

LEASE_S = 2.0


def test_two_runners_takeover_after_lease_expiry(pg_db_url: str, tmp_path: Path) -> None:
    log = tmp_path / "evals.log"
    spec = {
        "problem": "zdt1",
        "pop_size": 10,
        "generations": 6,
        "seed": 99,
        "problem_config": {"n_var": 5, "eval_delay": 0.03, "eval_log": str(log)},
    }
    pg_url = pg_db_url
    sessions = session_factory(get_engine(pg_url))
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    args = ["--lease-seconds", str(LEASE_S), "--heartbeat-seconds", "0.3", "--poll-seconds", "0.05"]
    procs = {
        name: start_runner(pg_url, job_id, *args, "--owner", name, log_path=tmp_path / f"{name}.out")
        for name in ("runner-a", "runner-b")
    }
    owners_seen: list[str] = []
    try:
        # watch the lease until generation 2 is committed and generation 3 is under way
        deadline = time.monotonic() + 60
        while True:
            with sessions() as s:
                job = reads.get_job(s, job_id=job_id)
            if job.lease_owner and (not owners_seen or owners_seen[-1] != job.lease_owner):
                owners_seen.append(job.lease_owner)
            if job.generations_done >= 2:
                break
            assert time.monotonic() < deadline, "no progress"
            time.sleep(0.01)
        assert len(owners_seen) == 1, f"lease changed hands while its owner was alive: {owners_seen}"
        owner = owners_seen[0]
        other = "runner-b" if owner == "runner-a" else "runner-a"
        time.sleep(0.1)  # now mid generation 3
        with sessions() as s:
            expires_at = reads.get_job(s, job_id=job_id).lease_expires_at
            killed_at_db = repo.db_now(s)
        killed_pid = procs[owner].pid
        sigkill(procs[owner])
        killed_at = time.time()
        assert procs[other].wait(timeout=90) == 0, (tmp_path / f"{other}.out").read_text()[-2000:]
    finally:
        for p in procs.values():
            if p.poll() is None:
                sigkill(p)

    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        final = reads.load_latest_generation(s, job_id=job_id)
    assert job.status == "completed" and job.claims == 2
    ref = reference_run(spec)
    assert final is not None
    assert final.X.tobytes() == ref[-1].X.tobytes() and final.F.tobytes() == ref[-1].F.tobytes()

    runs = read_eval_log(log)
    by_pid: dict[int, list[float]] = {}
    for pid, t, _ in runs:
        by_pid.setdefault(pid, []).append(t)
    assert set(by_pid) >= {killed_pid} and len(by_pid) == 2, by_pid.keys()
    survivor_times = next(v for k, v in by_pid.items() if k != killed_pid)
    # never at the same time: every evaluation of the killed owner precedes every one of the other,
    # and the other started only after the lease (stamped by the database clock) had expired
    assert max(by_pid[killed_pid]) <= killed_at
    assert min(survivor_times) > killed_at
    assert min(survivor_times) >= killed_at + (expires_at - killed_at_db) - 0.05
    assert len(runs) <= ref[-1].n_eval + 1
