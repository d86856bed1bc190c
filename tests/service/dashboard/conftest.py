"""Fixtures of the dashboard tests: a real database with finished jobs (run by the real runner in
subprocesses), a real server process (uvicorn on a free port) and headless Debian Chromium.

Built once per session: the jobs take ~30 s of rollouts on 2 cores, the browser ~1 s.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from service.jobs.spec import validate_job
from tests.service.helpers import REPO, catgait_cmd

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
SCREENSHOTS = REPO / "artifacts" / "screenshots"
TOKEN = "dashboard-test-token"

ZDT_SPEC = {"problem": "zdt1", "pop_size": 12, "generations": 5, "seed": 3}
FIXED_SPEC = {
    "problem": "fixed-speed",
    "pop_size": 6,
    "generations": 2,
    "seed": 5,
    "trial_seconds": 3.0,
    "seed_with_reference": True,
}



def cpg_spec() -> dict:
    """A cpg-gru job seeded with a shipped initialised genome (its Fig. 16 card): 4 x 2, 3.5 s at
    1.3 m/s, the torque-held genome between its anchors, whose walk is regular enough for the gait
    readout to find a stride past its 1 s warm-up (the slow genomes' 3.5 s walks show none)."""
    from catgait_core.cpg import anchors
    from catgait_core.cpg import genome as cg

    data = anchors.load(anchors.TORQUE_REFINED)
    return {"problem": "cpg-gru", "pop_size": 4, "generations": 2, "seed": 1, "seed_with_reference": True,
            "seed_spread": 0.0003, "trial_seconds": 3.5, "keep_every_k": 1,
            "problem_config": {"speed_start": 1.3, "speed_end": 1.3, **cg.problem_config_of(data),
                               "init_genome": [float(v) for v in cg.from_dict(data)]}}


@dataclass(frozen=True)
class Server:
    url: str
    db_url: str
    token: str
    zdt_job: int
    fixed_job: int
    cpg_job: int
    log: Path

    def client(self, auth: bool = False) -> httpx.Client:
        headers = {"Authorization": f"Bearer {self.token}"} if auth else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=120)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run_jobs(db_url: str, job_ids: list[int], log: Path) -> None:
    """The real runner (`catgait run-job`, serial evaluator), one process per job, in parallel."""
    procs = [
        subprocess.Popen(
            catgait_cmd("run-job", "--db", db_url, "--job", str(j), "--evaluator", "serial"),
            stdout=open(log, "ab"),  # noqa: SIM115 - the child writes to it for as long as it runs
            stderr=subprocess.STDOUT,
            cwd=str(REPO),
        )
        for j in job_ids
    ]
    for p in procs:
        assert p.wait(timeout=300) == 0, f"runner failed, see {log}"


def wait_healthy(url: str, proc: subprocess.Popen, log: Path, timeout: float = 60.0) -> None:
    """Block until the server at `url` answers /healthz; kill it and show its log if it never does."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            if httpx.get(f"{url}/healthz", timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise RuntimeError(f"server did not start:\n{log.read_text()[-3000:]}")
        time.sleep(0.2)


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    from service.storage import repository as repo
    from service.storage.engine import dispose_engines, get_engine, session_factory
    from service.storage.migrate import upgrade

    tmp = tmp_path_factory.mktemp("dashboard")
    db_url = f"sqlite:///{tmp / 'catgait.sqlite'}"
    log = tmp / "server.log"
    upgrade(db_url)
    sessions = session_factory(get_engine(db_url))
    with sessions() as s:
        zdt = repo.create_job(s, job=validate_job(ZDT_SPEC), name="zdt demo").id
        fixed = repo.create_job(s, job=validate_job(FIXED_SPEC), name="short walk").id
        cpg = repo.create_job(s, job=validate_job(cpg_spec()), name="cpg-gru from the shipped genome").id
    dispose_engines()
    _run_jobs(db_url, [zdt, fixed, cpg], log)

    port = _free_port()
    env = {**os.environ, "CATGAIT_DB_URL": db_url, "CATGAIT_API_TOKEN": TOKEN, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "uvicorn",
            "service.main:create_app",
            "--factory",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--log-level",
            "warning",
        ],
        stdout=open(log, "ab"),  # noqa: SIM115 - the server writes to it for as long as it runs
        stderr=subprocess.STDOUT,
        cwd=str(REPO),
        env=env,
    )
    url = f"http://127.0.0.1:{port}"
    wait_healthy(url, proc, log)
    try:
        yield Server(url, db_url, TOKEN, zdt, fixed, cpg, log)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists():
        pytest.skip(f"{CHROMIUM} is missing (apt-get install chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield b
        finally:
            b.close()


@pytest.fixture
def page(browser, server: Server):  # type: ignore[no-untyped-def]
    """A fresh browser context per test (own localStorage), failing the test on any JS error."""
    context = browser.new_context(viewport={"width": 1440, "height": 1000}, base_url=server.url, accept_downloads=True)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.set_default_timeout(30_000)
    yield pg
    context.close()
    assert not errors, f"JavaScript errors on the page: {errors}"


def screenshot(page, name: str) -> Path:  # type: ignore[no-untyped-def]
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path
