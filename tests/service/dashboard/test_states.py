"""Every dashboard page for every state a job can be in (pending, running with no feasible member,
paused, failed, cancelled, completed, pruned generations), in Debian's Chromium against a real server
process over a database written through the storage layer (tests/service/job_states.py)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from tests.service.dashboard.conftest import _free_port, screenshot, wait_healthy
from tests.service.helpers import REPO
from tests.service.job_states import POP, StateJobs, build_states

pytestmark = [pytest.mark.browser, pytest.mark.timeout(300)]

BADGE = {"pending": "queued", "running_infeasible": "running", "paused": "paused", "failed": "failed",
         "cancelled": "cancelled", "completed": "completed", "pruned": "completed"}


@dataclass(frozen=True)
class StatesServer:
    url: str
    jobs: StateJobs


@pytest.fixture(scope="module")
def states_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[StatesServer]:
    import os

    from service.storage.engine import dispose_engines, get_engine, session_factory
    from service.storage.migrate import upgrade

    tmp = tmp_path_factory.mktemp("states")
    db_url = f"sqlite:///{tmp / 'catgait.sqlite'}"
    upgrade(db_url)
    jobs = build_states(session_factory(get_engine(db_url)))
    dispose_engines()
    port = _free_port()
    log = tmp / "server.log"
    env = {**os.environ, "CATGAIT_DB_URL": db_url, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "uvicorn", "service.main:create_app", "--factory", "--host", "127.0.0.1",
         "--port", str(port), "--log-level", "warning"],
        stdout=open(log, "ab"), stderr=subprocess.STDOUT, cwd=str(REPO), env=env,  # noqa: SIM115
    )
    url = f"http://127.0.0.1:{port}"
    wait_healthy(url, proc, log)
    try:
        yield StatesServer(url, jobs)
    finally:
        proc.terminate()
        proc.wait(timeout=10)
        text = log.read_text(errors="replace")
        assert "Traceback" not in text and "500 Internal Server Error" not in text, text[-3000:]


@pytest.fixture
def spage(browser, states_server: StatesServer):  # type: ignore[no-untyped-def]
    """A fresh context; fails the test on any JavaScript error and on any request answered 5xx."""
    context = browser.new_context(viewport={"width": 1440, "height": 1000}, base_url=states_server.url)
    pg = context.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.on("response", lambda r: errors.append(f"{r.status} {r.url}") if r.status >= 500 else None)
    pg.set_default_timeout(30_000)
    yield pg
    context.close()
    assert not errors, errors


def test_job_page_works_in_every_state(spage, states_server: StatesServer) -> None:
    for name, jid in states_server.jobs.items():
        spage.goto(f"/jobs/{jid}")
        spage.wait_for_selector("body[data-ready]")
        spage.wait_for_selector(f"#job-status .badge.{BADGE[name]}")
        assert spage.locator("#job-error").is_hidden(), (name, spage.inner_text("#job-error"))
        if name == "pending":
            assert "waiting for generation 1" in spage.inner_text("#front-note")
        else:
            spage.wait_for_selector("#front-plot[data-generation]")
        if name == "failed":
            assert "the evaluator broke" in spage.inner_text("#control-msg")
        screenshot(spage, f"state-{name}")


def test_running_job_without_a_feasible_member_says_so_and_shows_the_population(spage, states_server) -> None:  # type: ignore[no-untyped-def]
    jid = states_server.jobs.running_infeasible
    spage.goto(f"/jobs/{jid}")
    spage.wait_for_selector('#front-plot[data-no-feasible="1"]')
    msg = spage.inner_text("#front-empty")
    assert "No feasible member yet" in msg, msg
    assert spage.is_checked("#show-population")
    spage.wait_for_function(f"() => document.getElementById('front-plot').dataset.points === '{POP}'")
    assert "No feasible member in any committed generation" in spage.inner_text("#conv-empty")
    screenshot(spage, "state-running-no-feasible")


def test_a_pruned_generation_front_point_opens_with_its_genome(spage, states_server) -> None:  # type: ignore[no-untyped-def]
    jid = states_server.jobs.pruned
    spage.goto(f"/jobs/{jid}")
    spage.wait_for_selector('#front-plot[data-generation="6"]')
    spage.fill("#gen-input", "2")  # generation 2's population genomes were pruned (keep_every_k=4)
    spage.locator("#gen-input").dispatch_event("change")
    spage.wait_for_selector('#front-plot[data-generation="2"]')
    point = spage.locator("#front-plot .scatterlayer .trace").last.locator("path.point").first
    box = point.bounding_box()
    spage.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    spage.wait_for_url("**/individuals/**")
    spage.wait_for_selector("body[data-ready]")
    spage.wait_for_selector("#genome-download:not(.hidden)")
    assert "pruned" not in spage.inner_text("#genome-note")
