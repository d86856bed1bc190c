"""Every read endpoint answers for every state a job can be in (the app in-process over a real
SQLite / PostgreSQL database written through the storage layer: see tests/service/job_states.py)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient

from service.main import create_app
from service.settings import Settings
from tests.service.job_states import POP, StateJobs, build_states


@pytest.fixture
def app_states(db_url: str, sessions) -> Iterator[tuple[TestClient, StateJobs]]:  # type: ignore[no-untyped-def]
    jobs = build_states(sessions)
    with TestClient(create_app(Settings(db_url=db_url))) as client:
        yield client, jobs


def test_empty_first_front_is_an_answer_not_a_500(app_states) -> None:  # type: ignore[no-untyped-def]
    client, jobs = app_states
    jid = jobs.running_infeasible
    for url in (f"/api/jobs/{jid}/pareto", f"/api/jobs/{jid}/pareto?generation=1"):
        r = client.get(url)
        assert r.status_code == 200, r.text
        front = r.json()
        assert front["size"] == 0 and front["objectives"] == [] and front["positions"] == []
        assert front["constraints"] == [] and front["genomes"] == [] and not front["hypervolume"]
    pop = client.get(f"/api/jobs/{jid}/generations/2").json()
    assert pop["size"] == POP and all(cv > 0 for cv in pop["cv"]) and set(pop["rank"]) == {-1}
    hist = client.get(f"/api/jobs/{jid}/history").json()
    assert [g["n_feasible"] for g in hist["generations"]] == [0, 0]
    assert all(g["objectives"] is None and not g["hypervolume"] for g in hist["generations"])
    job = client.get(f"/api/jobs/{jid}").json()
    assert job["status"] == "running" and job["generation"] == 2 and not job["hypervolume"]


def test_every_state_reads_cleanly(app_states) -> None:  # type: ignore[no-untyped-def]
    client, jobs = app_states
    expected = {"pending": "queued", "running_infeasible": "running", "paused": "paused", "failed": "failed",
                "cancelled": "cancelled", "completed": "completed", "pruned": "completed"}
    for name, jid in jobs.items():
        job = client.get(f"/api/jobs/{jid}").json()
        assert job["status"] == expected[name], (name, job)
        hist = client.get(f"/api/jobs/{jid}/history")
        assert hist.status_code == 200, (name, hist.text)
        assert len(hist.json()["generations"]) == job["generation"]
        if job["generation"] == 0:
            r = client.get(f"/api/jobs/{jid}/pareto")
            assert r.status_code == 404 and "no committed generation" in r.json()["detail"], (name, r.text)
            continue
        for gen in range(1, job["generation"] + 1):
            for url in (f"/api/jobs/{jid}/pareto?generation={gen}", f"/api/jobs/{jid}/generations/{gen}"):
                r = client.get(url)
                assert r.status_code == 200, (name, url, r.text)
    failed = client.get(f"/api/jobs/{jobs.failed}").json()
    assert failed["error"].startswith("RuntimeError: the evaluator broke")


def test_members_and_evaluations_summaries(app_states) -> None:  # type: ignore[no-untyped-def]
    client, jobs = app_states
    jid = jobs.completed
    pop = client.get(f"/api/jobs/{jid}/generations/3").json()
    members = client.get(f"/api/jobs/{jid}/generations/3/members").json()["members"]
    assert [m["position"] for m in members] == list(range(POP))
    assert [[m["generation"], m["index"]] for m in members] == [[o["generation"], o["index"]] for o in pop["origin"]]
    assert [m["objectives"] for m in members] == pop["objectives"] and [m["rank"] for m in members] == pop["rank"]
    for m in members:
        ind = client.get(f"/api/jobs/{jid}/individuals/{m['generation']}/{m['index']}").json()
        assert m["metrics"] == ind["metrics"] and m["worker"] == ind["worker"] and m["status"] == ind["status"]
    key = sorted(members[0]["metrics"])[0]  # one of the stored metrics, and one that does not exist
    some = client.get(f"/api/jobs/{jid}/generations/3/members?metrics={key},no_such_metric").json()["members"]
    assert [{k: v for k, v in m.items() if k != "metrics"} for m in some] == \
        [{k: v for k, v in m.items() if k != "metrics"} for m in members]
    assert [m["metrics"] for m in some] == [{key: m["metrics"][key]} for m in members]
    r = client.get(f"/api/jobs/{jid}/generations/3/members?metrics=a,,b")
    assert r.status_code == 422 and "metrics" in r.json()["detail"]
    ev = client.get(f"/api/jobs/{jid}/evaluations").json()
    assert ev["counts"] == {"done": 3 * POP} and ev["problems"] == []
    assert sum(w["evaluations"] for w in ev["workers"]) == 3 * POP and len(ev["workers"]) == 2
    assert client.get("/api/jobs/99999/evaluations").status_code == 404
    assert client.get(f"/api/jobs/{jobs.pending}/generations/1/members").status_code == 404


def test_an_undecodable_body_is_400_and_a_bad_field_422(app_states) -> None:  # type: ignore[no-untyped-def]
    client, _ = app_states
    r = client.post("/api/jobs", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code == 400 and r.json()["detail"].startswith("request body is not valid JSON"), r.text
    r = client.post("/api/jobs", json={"problem": "zdt1", "pop_size": 1})
    assert r.status_code == 422 and "pop_size" in r.json()["detail"], r.text


def test_every_point_of_every_past_front_opens(app_states) -> None:  # type: ignore[no-untyped-def]
    client, jobs = app_states
    jid = jobs.pruned  # keep_every_k=4, 6 generations: populations 2, 3 and 5 pruned
    pruned = [g for g in range(1, 7) if not client.get(f"/api/jobs/{jid}/generations/{g}").json()["genomes_retained"]]
    assert pruned == [2, 3, 5]
    for gen in range(1, 7):
        front = client.get(f"/api/jobs/{jid}/pareto?generation={gen}").json()
        assert front["size"] > 0 and front["genomes_retained"] and len(front["genomes"]) == front["size"], gen
        for o, x in zip(front["origin"], front["genomes"], strict=True):
            url = f"/api/jobs/{jid}/individuals/{o['generation']}/{o['index']}"
            assert client.get(url).json()["genome"] == x, (gen, o)
            assert client.get(f"{url}/genome.json").status_code == 200
    r = client.get(f"/api/jobs/{jid}/generations/2/genomes")
    assert r.status_code == 404 and "first front" in r.json()["detail"]
