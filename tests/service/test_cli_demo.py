"""`catgait demo` as a process: it reuses a finished demo job, SIGTERM stops its server child too, a
server that dies under it is a non-zero exit with a message, and its trials are long enough for
every analysis the dashboard and `catgait report` make."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from service.cli.demo import DEMO_SPEC
from tests.service.api.conftest import free_port
from tests.service.helpers import REPO
from tests.service.job_states import completed_job

pytestmark = pytest.mark.timeout(240)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is dead for our purposes
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False


def _wait_dead(pid: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while _alive(pid):
        assert time.monotonic() < deadline, f"process {pid} still alive"
        time.sleep(0.1)


@pytest.fixture
def demo_db(tmp_path: Path, sessions, db_url: str) -> tuple[str, int]:  # type: ignore[no-untyped-def]
    if not db_url.startswith("sqlite"):
        pytest.skip("the demo runs on the embedded SQLite")
    spec = {k: v for k, v in DEMO_SPEC.items() if k != "name"}
    return db_url, completed_job(sessions, spec, DEMO_SPEC["name"], generations=DEMO_SPEC["generations"])


def _start_demo(db_url: str, cwd: Path) -> tuple[subprocess.Popen[str], int, int, list[str]]:
    """The demo until it says the server keeps running; returns it, the server's pid and port, its lines."""
    port = free_port()
    proc = subprocess.Popen(
        [sys.executable, "-m", "service.cli", "demo", "--port", str(port), "--db", db_url, "--evaluator", "serial"],
        cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    server_pid = None
    assert proc.stdout is not None
    try:
        for line in proc.stdout:
            lines.append(line.rstrip())
            if line.startswith("server pid "):
                server_pid = int(line.split()[2])
            if "keeps running" in line:
                break
        assert server_pid is not None and lines and "keeps running" in lines[-1], lines
    except BaseException:
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the demo stops its server child
        proc.communicate(timeout=60)
        raise
    return proc, server_pid, port, lines


def test_demo_reuses_its_finished_job_and_sigterm_stops_the_server(demo_db, tmp_path: Path) -> None:
    db_url, job_id = demo_db
    proc, server_pid, port, lines = _start_demo(db_url, tmp_path)
    try:
        assert any(line.startswith(f"reusing job {job_id} (completed)") for line in lines), lines
        assert httpx.get(f"http://127.0.0.1:{port}/api/jobs").json()["total"] == 1  # no second identical job
        proc.send_signal(signal.SIGTERM)
        rest = proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, rest
    assert "SIGTERM" in rest and "Traceback" not in rest, rest
    _wait_dead(server_pid)
    with pytest.raises(httpx.HTTPError):
        httpx.get(f"http://127.0.0.1:{port}/healthz", timeout=2)


def test_a_dead_server_is_a_nonzero_exit_with_a_message(demo_db, tmp_path: Path) -> None:
    db_url, _ = demo_db
    proc, server_pid, _, _ = _start_demo(db_url, tmp_path)
    try:
        os.kill(server_pid, signal.SIGKILL)
        rest = proc.communicate(timeout=60)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode != 0, rest
    assert "`catgait serve` exited with code -9" in rest and "Traceback" not in rest, rest


def test_demo_trials_are_long_enough_for_the_gait_analysis() -> None:
    """The seeded reference walk, at the demo's trial length: a stride and phase offsets are measured."""
    from catgait_core.problems.fixed_speed import FixedSpeedProblem
    from catgait_core.reference import reference_genome

    ev = FixedSpeedProblem(seconds=DEMO_SPEC["trial_seconds"]).evaluate(reference_genome())
    m = ev.metrics
    assert all(g <= 0 for g in ev.constraints), ev.constraints
    assert math.isfinite(m["stride_frequency"]) and m["stride_frequency"] > 0
    for leg in ("FR", "HL", "HR"):
        assert math.isfinite(m[f"phase_{leg}"]), (leg, m)
    assert math.isfinite(m["stride_length"]) and m["stride_length"] > 0
