"""Bit-identical resume with real processes: `catgait run-job` is SIGKILLed at random moments (mid
generation and between generations, several times), restarted each time, and must end with exactly
the populations of an uninterrupted run, without re-running evaluations that had finished."""

from __future__ import annotations

import hashlib
import random
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from sqlalchemy import func, select

from service.jobs.spec import validate_job
from service.storage import reads
from service.storage import repository as repo
from service.storage.arrays import unpack
from service.storage.engine import get_engine, session_factory
from service.storage.models import EvaluationRow, GenerationRow
from tests.service.helpers import read_eval_log, reference_run, sigkill, start_runner

pytestmark = [pytest.mark.slow, pytest.mark.timeout(180)]

LEASE = ["--lease-seconds", "1.2", "--heartbeat-seconds", "0.2", "--poll-seconds", "0.1"]


def _snapshot(sessions, job_id: int) -> dict:  # type: ignore[no-untyped-def]
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        pending = s.execute(
            select(GenerationRow.gen, GenerationRow.n_offspring).where(
                GenerationRow.job_id == job_id, GenerationRow.state == "pending"
            )
        ).one_or_none()
        stored = 0
        if pending is not None:
            stored = s.execute(
                select(func.count()).where(
                    EvaluationRow.job_id == job_id, EvaluationRow.gen == pending.gen, EvaluationRow.status != "pending"
                )
            ).scalar_one()
        total = s.execute(
            select(func.count()).where(EvaluationRow.job_id == job_id, EvaluationRow.status != "pending")
        ).scalar_one()
        return {
            "status": job.status,
            "gens": job.generations_done,
            "pending": pending.gen if pending else None,
            "n_off": pending.n_offspring if pending else 0,
            "stored_pending": stored,
            "stored_total": total,
        }


def _stored_keys(sessions, job_id: int) -> set[tuple[int, int]]:  # type: ignore[no-untyped-def]
    with sessions() as s:
        rows = s.execute(
            select(EvaluationRow.gen, EvaluationRow.idx).where(
                EvaluationRow.job_id == job_id, EvaluationRow.status != "pending"
            )
        ).all()
    return {(r.gen, r.idx) for r in rows}


def _wait(sessions, job_id: int, proc, cond, timeout: float = 30.0) -> dict:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        snap = _snapshot(sessions, job_id)
        if cond(snap) or snap["status"] == "completed" or proc.poll() is not None:
            return snap
        time.sleep(0.005)
    raise AssertionError(f"runner made no progress in {timeout}s: {snap}")


def test_sigkill_resume_is_bit_identical(db_url: str, tmp_path: Path) -> None:
    log = tmp_path / "evals.log"
    spec = {
        "problem": "zdt1",
        "pop_size": 12,
        "generations": 7,
        "seed": 20240601,
        "keep_every_k": 1,  # keep every genome so the test can map stored results to log lines
        "problem_config": {"n_var": 6, "eval_delay": 0.025, "eval_log": str(log)},
    }
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    rnd = random.Random(7)
    kills: list[tuple[str, dict]] = []
    stored_at_kill: list[tuple[float, set[tuple[int, int]]]] = []
    for kind in ["mid", "between", "random", "mid", "random", "between"]:
        before = _snapshot(sessions, job_id)
        if before["status"] == "completed":
            break
        proc = start_runner(db_url, job_id, *LEASE, log_path=tmp_path / "runner.out")
        if kind == "mid":  # results of the pending generation partly stored, some by this process
            snap = _wait(
                sessions,
                job_id,
                proc,
                lambda s, b=before: s["stored_total"] > b["stored_total"] and 0 < s["stored_pending"] < s["n_off"] - 1,
            )
        elif kind == "between":  # right after a commit: the next generation not (or barely) started
            snap = _wait(sessions, job_id, proc, lambda s, b=before: s["gens"] > b["gens"])
        else:
            _wait(sessions, job_id, proc, lambda s, b=before: s["stored_total"] > b["stored_total"])
            time.sleep(rnd.uniform(0.0, 0.6))
            snap = _snapshot(sessions, job_id)
        assert proc.poll() is None, (tmp_path / "runner.out").read_text()[-2000:]
        sigkill(proc)
        killed_at = time.time()
        kills.append((kind, snap))
        stored_at_kill.append((killed_at, _stored_keys(sessions, job_id)))
    proc = start_runner(db_url, job_id, *LEASE, log_path=tmp_path / "runner.out")
    assert proc.wait(timeout=90) == 0, (tmp_path / "runner.out").read_text()[-2000:]

    assert len(kills) >= 5, kills
    assert any(k == "mid" and 0 < s["stored_pending"] for k, s in kills), kills
    ref = reference_run(spec)
    with sessions() as s:
        job = reads.get_job(s, job_id=job_id)
        assert job.status == "completed" and job.generations_done == 7
        rows = s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id).order_by(GenerationRow.gen)).all()
        assert [r.gen for r in rows] == list(range(1, 8))
        for r, st in zip(rows, ref, strict=True):  # every generation's population, not just the last
            assert unpack(r.pop_f).tobytes() == st.F.tobytes(), f"generation {r.gen} F differs"
            assert unpack(r.pop_rank).tobytes() == st.rank.tobytes()
        final = reads.load_latest_generation(s, job_id=job_id)
        assert final is not None
        assert final.X.tobytes() == ref[-1].X.tobytes()
        assert final.F.tobytes() == ref[-1].F.tobytes()
        assert final.n_eval == ref[-1].n_eval
        # the database's own record: no finished evaluation was handed to an evaluator again
        ev_times = s.execute(
            select(EvaluationRow.dispatched_at, EvaluationRow.finished_at, EvaluationRow.status).where(
                EvaluationRow.job_id == job_id
            )
        ).all()
        assert all(r.status == "done" and r.dispatched_at <= r.finished_at for r in ev_times)
        n_rows = s.execute(select(func.count()).where(EvaluationRow.job_id == job_id)).scalar_one()
        assert job.claims == len(kills) + 1
    total = ref[-1].n_eval
    assert n_rows == total
    # independent witness: the problem itself logged every evaluation it really ran
    runs = read_eval_log(log)
    per_genome = Counter(h for _, _, h in runs)
    assert len(per_genome) == total
    with sessions() as s:
        offspring = {
            r.gen: unpack(r.offspring_x)
            for r in s.execute(
                select(GenerationRow.gen, GenerationRow.offspring_x).where(GenerationRow.job_id == job_id)
            )
        }
    digest = {(g, i): hashlib.sha1(x.tobytes()).hexdigest()[:16] for g, X in offspring.items() for i, x in enumerate(X)}
    # no evaluation whose result was in the database at a kill ran again after that kill
    for killed_at, stored in stored_at_kill:
        done_before = {digest[k] for k in stored}
        rerun = [h for _, t, h in runs if t > killed_at and h in done_before]
        assert not rerun, f"{len(rerun)} stored evaluations were run again after a kill"
    # only work in flight at a kill is repeated: the running evaluation, and at most one result the
    # writer thread had not yet stored
    assert len(runs) <= total + 2 * len(kills), (len(runs), total, kills)
    assert np.isfinite(final.F).all()
