"""The startup warm-up (`service.api.warmup`): it runs before the first request, on an empty database
as on one with jobs, reads and keeps nothing of any job, leaves every response as it was, and a
failing warm-up does not stop the server; the serving process's app then freezes its heap, others do not."""

from __future__ import annotations

import gc
import logging
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

import service.main
from service.api import hypervolume as hvmod
from service.api import warmup
from service.api.views import history as history_view
from service.main import create_app
from service.settings import Settings
from tests.service.test_history_points import _job

CACHES = {"points": history_view.HISTORY_POINTS, "counters": history_view.GENERATION_COUNTERS, "hv": hvmod.HV_CACHE}


def _paths(job_id: int) -> list[str]:
    """The history as the dashboard asks for it (first load, poll) and as API clients do, and the job."""
    h = f"/api/jobs/{job_id}/history"
    return [f"{h}?max_points=1000", h, f"{h}?since=4", f"{h}?max_points=3", f"{h}?since=2&max_points=2",
            f"/api/jobs/{job_id}", f"/api/jobs/{job_id}/pareto?generation=9&genomes=false"]


def _keys_of(ns: str) -> list[Any]:
    """The process caches' entries of the database namespace `ns`."""
    return [k for cache in CACHES.values() for k in list(cache._data) if ns in k]


def _warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.name == warmup.log.name and r.levelno >= logging.WARNING]


def test_warm_up_runs_at_startup_on_an_empty_database(db_url: str, monkeypatch: pytest.MonkeyPatch,
                                                       caplog: pytest.LogCaptureFixture) -> None:
    ran: list[FastAPI] = []

    async def spy(app: FastAPI) -> None:
        await warmup.warm_up(app)
        ran.append(app)

    monkeypatch.setattr(service.main, "warm_up", spy)
    app = create_app(Settings(db_url=db_url))
    with caplog.at_level(logging.WARNING), TestClient(app) as client:
        assert ran == [app]  # before any request
        assert client.get("/api/jobs").json()["items"] == []
    assert _warnings(caplog) == []  # every statement it runs exists at the current schema


def test_warm_up_keeps_nothing_of_a_job_and_changes_no_response(db_url: str, sessions,  # type: ignore[no-untyped-def]
                                                                caplog: pytest.LogCaptureFixture) -> None:
    with sessions() as s:
        job_ids = [_job(s, "cpg-gru", 9), _job(s, "zdt1", 9)]
    warm = create_app(Settings(db_url=db_url))
    with caplog.at_level(logging.WARNING), TestClient(warm) as client:
        assert _keys_of(warm.state.cache_ns) == []  # nothing of either job read into a cache at startup
        bodies = {p: client.get(p) for j in job_ids for p in _paths(j)}
    assert _warnings(caplog) == []
    assert all(r.status_code == 200 for r in bodies.values())

    async def no_warm_up(_app: FastAPI) -> None:
        return None

    cold = create_app(Settings(db_url=db_url))
    cold.state.cache_ns += "#cold"  # its own cache entries: every body read from the database again
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(service.main, "warm_up", no_warm_up)
        with TestClient(cold) as client:
            for path, warm_response in bodies.items():
                assert client.get(path).content == warm_response.content, path


def test_a_failing_warm_up_only_logs(db_url: str, monkeypatch: pytest.MonkeyPatch,
                                     caplog: pytest.LogCaptureFixture) -> None:
    def broken(*_args: Any, **_kwargs: Any) -> None:
        raise RuntimeError("database gone")

    monkeypatch.setattr(warmup.reads, "generation_counters", broken)
    with caplog.at_level(logging.WARNING), TestClient(create_app(Settings(db_url=db_url))) as client:
        assert client.get("/healthz").status_code == 200
    assert any("warm-up failed" in m for m in _warnings(caplog))


def test_only_the_serving_app_freezes_its_startup_heap(db_url: str) -> None:
    before = gc.get_freeze_count()
    with TestClient(create_app(Settings(db_url=db_url))) as client:
        assert client.get("/healthz").status_code == 200
    assert gc.get_freeze_count() == before  # an app made by a test or a script leaves the collector alone
    try:
        with TestClient(create_app(Settings(db_url=db_url), freeze_heap=True)) as client:
            assert gc.get_freeze_count() > before  # as `catgait serve` makes it: frozen before the first request
            assert client.get("/api/jobs").status_code == 200
    finally:
        gc.unfreeze()  # back to the oldest generation: this test process collects them as usual


def test_startup_describes_the_problems_of_the_stored_jobs(db_url: str, sessions) -> None:  # type: ignore[no-untyped-def]
    """The catalogue entries of the problems some job names are built on a thread at startup (a job
    page's first request needs its problem's entry; cpg-gru's imports PyTorch), no other problem's."""
    from service.api import catalogue
    from service.jobs.spec import validate_job
    from service.storage import repository as repo

    with sessions() as s:
        for _ in range(2):
            repo.create_job(s, job=validate_job({"problem": "zdt2", "pop_size": 4, "generations": 2, "seed": 1}))
    catalogue.description.cache_clear()
    app = create_app(Settings(db_url=db_url))
    with TestClient(app) as client:
        app.state.problem_warmup.join(30)
        assert catalogue.description.cache_info().currsize == 1  # zdt2, built before any request asked
        misses = catalogue.description.cache_info().misses
        assert client.get("/api/problems/zdt2").json()["name"] == "zdt2"
        assert catalogue.description.cache_info().misses == misses  # served from what startup built
