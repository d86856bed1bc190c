"""/metrics counts as things happen (a scrape never reads the evaluations table) and /history
downsamples without changing a point: in process, over a real database and a real runner."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from service.jobs.spec import validate_job
from service.main import create_app
from service.runner.runner import JobRunner
from service.settings import Settings
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory
from workers.local import SerialEvaluator

pytestmark = pytest.mark.timeout(120)

SPEC = {"problem": "zdt1", "pop_size": 8, "generations": 13, "seed": 3, "problem_config": {"n_var": 4}}


def _samples(text: str) -> dict[str, float]:
    out = {}
    for line in text.splitlines():
        if line and not line.startswith("#"):
            name, value = line.rsplit(" ", 1)
            out[name] = float(value)
    return out


def _sum(samples: dict[str, float], pattern: str) -> float:
    return sum(v for k, v in samples.items() if re.fullmatch(pattern, k))


def test_metrics_are_counted_where_they_happen_and_history_downsamples(db_url: str) -> None:
    app = create_app(Settings(db_url=db_url))
    with TestClient(app) as client:
        before = _samples(client.get("/metrics").text)
        sessions = session_factory(get_engine(db_url))
        with sessions() as s:
            job_id = repo.create_job(s, job=validate_job(SPEC)).id
        runner = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=5, heartbeat_seconds=0.2)
        assert runner.run_forever(job_id=job_id, once=True)[0].outcome == "completed"
        n_eval = 8 * 13

        statements: list[str] = []
        engine = app.state.engine
        listener = lambda conn, cursor, stmt, *a: statements.append(stmt)  # noqa: E731
        event.listen(engine, "before_cursor_execute", listener)
        try:
            r = client.get("/metrics")
        finally:
            event.remove(engine, "before_cursor_execute", listener)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/plain")
        tables = {t.lower() for q in statements for t in re.findall(r"\b(?:FROM|JOIN)\s+(\w+)", q, re.I)}
        assert tables == {"jobs"}, statements  # one row per job; never the evaluations table
        after = _samples(r.text)
        delta = {k: after.get(k, 0.0) - before.get(k, 0.0) for k in after}
        assert delta['catgait_evaluation_results{status="done"}'] == n_eval
        assert after['catgait_evaluation_results{status="pending"}'] == 0
        assert delta['catgait_evaluation_seconds_count{problem="zdt1"}'] == n_eval
        assert _sum(delta, r"catgait_worker_results_total\{worker=.*\}") == n_eval
        assert delta["catgait_generation_commit_seconds_count"] == 13
        assert after['catgait_jobs{status="completed"}'] >= 1

        full = client.get(f"/api/jobs/{job_id}/history").json()["generations"]
        assert [p["generation"] for p in full] == list(range(1, 14))
        small = client.get(f"/api/jobs/{job_id}/history", params={"max_points": 4}).json()["generations"]
        gens = [p["generation"] for p in small]
        assert len(gens) == 4 and gens[0] == 1 and gens[-1] == 13 and gens == sorted(set(gens))
        by_gen = {p["generation"]: p for p in full}
        assert all(p == by_gen[p["generation"]] for p in small)  # the same points, not averages
        since = client.get(f"/api/jobs/{job_id}/history", params={"max_points": 3, "since": 6}).json()
        assert [p["generation"] for p in since["generations"]][::2] == [6, 13]
        assert all(p == by_gen[p["generation"]] for p in since["generations"])
        bad = client.get(f"/api/jobs/{job_id}/history", params={"max_points": 1})
        assert bad.status_code == 422 and "max_points" in bad.text
