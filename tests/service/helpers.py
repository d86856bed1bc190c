"""Shared helpers for the service tests: reference runs, runner subprocesses, DB polling."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from catgait_core.problems.registry import make_problem
from service.jobs.spec import validate_job
from service.jobs.state import AlgorithmState
from service.runner.algorithm import Nsga2Driver
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory

REPO = Path(__file__).resolve().parents[2]


def reference_run(spec_data: dict[str, Any]) -> list[AlgorithmState]:
    """An uninterrupted in-memory run (no database, no restore): the state after every generation."""
    spec = validate_job(spec_data).spec
    config = {k: v for k, v in spec.problem_kwargs().items() if k not in ("eval_delay", "eval_log")}
    problem = make_problem(spec.problem, **config)
    driver = Nsga2Driver(spec, problem)
    states = []
    for _ in range(spec.generations):
        X = driver.ask()
        evs = [problem.evaluate(x) for x in X]
        F = np.array([e.objectives for e in evs])
        G = np.array([e.constraints for e in evs]).reshape(len(X), problem.n_constr)
        driver.tell(F, G)
        states.append(driver.capture())
    return states


def catgait_cmd(*args: str) -> list[str]:
    exe = Path(sys.executable).parent / "catgait"
    if exe.exists():
        return [str(exe), *args]
    return [sys.executable, "-c", "import sys; from service.cli import main; sys.exit(main())", *args]


def start_runner(db_url: str, job_id: int, *extra: str, log_path: Path | None = None) -> subprocess.Popen:
    """`catgait run-job` in its own process group (so SIGKILL reaches any child it has)."""
    out = open(log_path, "ab") if log_path is not None else subprocess.DEVNULL  # noqa: SIM115
    return subprocess.Popen(
        catgait_cmd("run-job", "--db", db_url, "--job", str(job_id), *extra),
        stdout=out,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        cwd=str(REPO),
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def sigkill(proc: subprocess.Popen) -> None:
    """SIGKILL the runner's whole process group (only processes this test started)."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=10)


def logged_zdt1(log: Path, *, n_var: int, eval_delay: float, **spec: Any) -> dict[str, Any]:
    """A zdt1 job whose evaluations are slowed by `eval_delay` and appended to `log` (see
    `read_eval_log`): what the kill and takeover tests need to stop runners mid-generation and tell
    which process ran which evaluation."""
    return {"problem": "zdt1", **spec,
            "problem_config": {"n_var": n_var, "eval_delay": eval_delay, "eval_log": str(log)}}


def create_job_at(db_url: str, spec_data: dict[str, Any]) -> tuple[sessionmaker[Session], int]:
    """Sessions on `db_url` and the id of a new job with this spec, for tests whose runners are
    separate processes."""
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        return sessions, repo.create_job(s, job=validate_job(spec_data)).id


def read_eval_log(path: Path) -> list[tuple[int, float, str]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        pid, t, h = line.split()
        rows.append((int(pid), float(t), h))
    return rows
