"""Bit-identical resume with chunked and with node-level Ray dispatch: `catgait run-job --evaluator ray
--ray-chunk 3` / `--ray-node-dispatch` (its own local Ray) is SIGKILLed mid-generation, twice,
restarted, and must end with exactly the populations of an uninterrupted in-memory run."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import select

from service.jobs.spec import validate_job
from service.storage import reads
from service.storage import repository as repo
from service.storage.arrays import unpack
from service.storage.engine import get_engine, session_factory
from service.storage.models import GenerationRow
from tests.service.helpers import reference_run, sigkill, start_runner
from tests.service.test_runner_kill import LEASE, _snapshot, _wait

pytestmark = [pytest.mark.slow, pytest.mark.timeout(600)]


@pytest.mark.parametrize("dispatch", [["--ray-chunk", "3"], ["--ray-node-dispatch"]], ids=["chunked", "node"])
def test_sigkilled_chunked_ray_runner_resumes_bit_identically(db_url: str, tmp_path: Path,
                                                              dispatch: list[str]) -> None:
    if "--ray-node-dispatch" in dispatch and db_url.startswith("sqlite"):
        pytest.skip("the evaluator never touches the database: node dispatch is resumed on PostgreSQL only (CI time)")
    spec = {"problem": "zdt1", "pop_size": 16, "generations": 4, "seed": 31, "keep_every_k": 1,
            "problem_config": {"n_var": 6, "eval_delay": 0.1}}
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec)).id
    args = ["--evaluator", "ray", *dispatch, *LEASE]
    out = tmp_path / "runner.out"
    killed_mid = 0
    for _ in range(2):
        before = _snapshot(sessions, job_id)
        proc = start_runner(db_url, job_id, *args, log_path=out)
        snap = _wait(sessions, job_id, proc, lambda s, b=before: s["stored_total"] > b["stored_total"]
                     and 0 < s["stored_pending"] < s["n_off"], timeout=240)
        assert proc.poll() is None, out.read_text()[-3000:]
        sigkill(proc)
        killed_mid += snap["stored_pending"] > 0
    proc = start_runner(db_url, job_id, *args, log_path=out)
    assert proc.wait(timeout=300) == 0, out.read_text()[-3000:]
    assert killed_mid == 2
    ref = reference_run(spec)
    with sessions() as s:
        assert reads.get_job(s, job_id=job_id).status == "completed"
        rows = list(s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id).order_by(GenerationRow.gen)))
        assert [r.gen for r in rows] == [1, 2, 3, 4]
        for r, st in zip(rows, ref, strict=True):
            assert unpack(r.pop_x).tobytes() == st.X.tobytes(), f"generation {r.gen} X differs"
            assert unpack(r.pop_f).tobytes() == st.F.tobytes() and unpack(r.pop_rank).tobytes() == st.rank.tobytes()


@pytest.mark.parametrize(
    ("args", "words"),
    [(["--ray-chunk", "2"], "--ray-chunk applies to --evaluator ray only"),
     (["--evaluator", "ray", "--ray-chunk", "0"], "--ray-chunk must be at least 1"),
     (["--ray-node-dispatch"], "--ray-node-dispatch applies to --evaluator ray only"),
     (["--evaluator", "ray", "--ray-node-dispatch", "--ray-chunk", "2"], "exclude each other")],
)
def test_bad_ray_chunk_is_a_clean_cli_error(db_url: str, args: list[str], words: str) -> None:
    import subprocess

    from tests.service.helpers import catgait_cmd

    r = subprocess.run(catgait_cmd("run-job", "--db", db_url, "--once", *args), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode != 0 and words in r.stderr and "Traceback" not in r.stderr, r.stderr
