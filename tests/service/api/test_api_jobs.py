"""The REST API against a real `catgait serve` process (serial evaluator) on SQLite and PostgreSQL:
validation, 404/409/413, the results endpoints checked against independent computations, exports."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from pymoo.indicators.hv import HV

from tests.service.api.conftest import Server, start_server, wait_for

pytestmark = pytest.mark.timeout(300)

ZDT_JOB = {"problem": "zdt1", "pop_size": 12, "generations": 6, "seed": 7, "keep_every_k": 2, "name": "api test"}


@pytest.fixture(scope="module")
def server(module_db: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    s = start_server(["--db", module_db, "--evaluator", "serial"], cwd=tmp_path_factory.mktemp("srv"))
    yield s
    s.stop()
    out = s.output()
    assert "Traceback" not in out and "500 Internal Server Error" not in out, out[-4000:]


@pytest.fixture(scope="module")
def client(server: Server) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=server.url, timeout=30) as c:
        yield c


@pytest.fixture(scope="module")
def done_job(client: httpx.Client) -> dict:
    r = client.post("/api/jobs", json=ZDT_JOB)
    assert r.status_code == 201, r.text
    assert r.json()["status"] == "queued" and r.json()["name"] == "api test"
    return wait_for(client, r.json()["id"], ("completed",))


def test_health_and_openapi_document(client: httpx.Client) -> None:
    h = client.get("/healthz").json()
    assert h["status"] == "ok" and h["database"] in ("sqlite", "postgresql") and h["schema_revision"]
    doc = client.get("/openapi.json").json()
    paths = doc["paths"]
    mine = (
        "/api/jobs",
        "/api/jobs/{job_id}",
        "/api/jobs/{job_id}/pause",
        "/api/jobs/{job_id}/resume",
        "/api/jobs/{job_id}/cancel",
        "/api/jobs/{job_id}/generations/{generation}",
        "/api/jobs/{job_id}/generations/{generation}/genomes",
        "/api/jobs/{job_id}/pareto",
        "/api/jobs/{job_id}/history",
        "/api/jobs/{job_id}/individuals/{generation}/{index}",
        "/api/jobs/{job_id}/export",
        "/healthz",
        "/metrics",
        "/api/problems",
    )
    for path in mine:
        assert path in paths, path
    for path in [p for p in mine if p.startswith("/api/jobs")]:
        for method, op in paths[path].items():
            ok = op["responses"].get("201") or op["responses"].get("200")
            assert ok is not None, (method, path)
            if not path.endswith("/export"):
                assert "$ref" in json.dumps(ok["content"]["application/json"]["schema"]), (method, path)
            assert "422" in op["responses"] and "404" in op["responses"] or path == "/api/jobs", (method, path)
            if method == "post":
                assert "401" in op["responses"] and op.get("security"), (method, path)


@pytest.mark.parametrize(
    ("body", "names"),
    [
        ({"problem": "no-such-problem"}, "problem"),
        ({"problem": "zdt1", "pop_size": 3}, "pop_size"),
        ({"problem": "zdt1", "generations": 0}, "generations"),
        ({"problem": "zdt1", "generations": -5}, "generations"),
        ({"problem": "fixed-speed", "trial_seconds": 0}, "trial_seconds"),
        ({"problem": "fixed-speed", "trial_seconds": -1.5}, "trial_seconds"),
        ({"problem": "zdt1", "popsize": 10}, "popsize"),
        ({"problem": "zdt1", "problem_config": {"n_var": 1}}, "problem_config"),
        ({"problem": "zdt1", "problem_config": {"eval_log": "/tmp/x"}}, "eval_log"),
        ({"problem": "zdt1", "problem_config": {"n_var": 10**9}}, "n_var"),
        ({"problem": "zdt1", "problem_config": {"eval_delay": 3600}}, "eval_delay"),
        ({"problem": "zdt1", "problem_config": {"bogus": 1}}, "bogus"),
        ({"problem": "zdt1", "trial_seconds": 2}, "trial_seconds"),
        ({"problem": "zdt1", "steady_batch": 5, "ask_ahead": 2}, "ask_ahead"),
        ({"problem": "zdt1", "ask_ahead": 1}, "ask_ahead: needs steady_batch"),
        ({"problem": "zdt1", "steady_inflight": 200}, "steady_inflight: needs steady_batch"),
        ({"pop_size": 10}, "problem"),
        ({"problem": "zdt1", "name": "bad\x00name"}, "name"),
    ],
)
def test_bad_specs_are_rejected_with_the_field_named(client: httpx.Client, body: dict, names: str) -> None:
    before = client.get("/api/jobs").json()["total"]
    r = client.post("/api/jobs", json=body)
    assert r.status_code == 422, r.text
    assert names in r.json()["detail"], r.json()
    assert client.get("/api/jobs").json()["total"] == before  # nothing written


def test_malformed_json_and_oversized_bodies(client: httpx.Client) -> None:
    before = client.get("/api/jobs").json()["total"]
    r = client.post("/api/jobs", content=b'{"problem": "zdt1",', headers={"Content-Type": "application/json"})
    assert r.status_code == 400 and "JSON" in r.json()["detail"]  # not JSON at all: a bad request
    big = json.dumps({"problem": "zdt1", "name": "x" * 2_000_000}).encode()
    r = client.post("/api/jobs", content=big, headers={"Content-Type": "application/json"})
    assert r.status_code == 413 and "max_body_bytes" in r.json()["detail"]

    def chunks() -> Iterator[bytes]:  # no Content-Length: chunked transfer encoding
        yield b'{"problem": "zdt1", "name": "'
        for _ in range(40):
            yield b"y" * 50_000
        yield b'"}'

    r = client.post("/api/jobs", content=chunks(), headers={"Content-Type": "application/json"})
    assert r.status_code == 413
    assert client.get("/api/jobs").json()["total"] == before


@pytest.mark.parametrize(
    "path",
    [
        "/api/jobs/987654",
        "/api/jobs/987654/generations/1",
        "/api/jobs/987654/pareto",
        "/api/jobs/987654/history",
        "/api/jobs/987654/individuals/1/0",
        "/api/jobs/987654/export?format=csv",
    ],
)
def test_unknown_job_is_404_naming_it(client: httpx.Client, path: str) -> None:
    r = client.get(path)
    assert r.status_code == 404 and "job 987654 not found" in r.json()["detail"], r.text


@pytest.mark.parametrize("action", ["pause", "resume", "cancel"])
def test_transition_of_unknown_job_is_404(client: httpx.Client, action: str) -> None:
    r = client.post(f"/api/jobs/987654/{action}")
    assert r.status_code == 404 and "987654" in r.json()["detail"]


def test_bad_path_and_query_parameters(client: httpx.Client, done_job: dict) -> None:
    jid = done_job["id"]
    for path in (
        "/api/jobs/abc",
        "/api/jobs/0",
        f"/api/jobs/{2**40}",
        f"/api/jobs/{jid}/generations/0",
        f"/api/jobs/{jid}/individuals/1/-1",
        "/api/jobs?limit=0",
        "/api/jobs?limit=1000",
        "/api/jobs?status=bogus",
        f"/api/jobs/{jid}/export?format=xlsx",
        f"/api/jobs/{jid}/history?since=0",
    ):
        r = client.get(path)
        assert r.status_code == 422, (path, r.text)
        assert isinstance(r.json()["detail"], str) and r.json()["detail"]
    r = client.get(f"/api/jobs/{jid}/generations/99")
    assert r.status_code == 404 and "generation 99" in r.json()["detail"]
    r = client.get(f"/api/jobs/{jid}/individuals/2/500")
    assert r.status_code == 404 and "individual 500" in r.json()["detail"]


def _hv(F: np.ndarray) -> float:
    scaled = (F - np.array([0.0, 0.0])) / np.array([1.1, 11.0])
    scaled = scaled[np.all(scaled < 1, axis=1)]
    return float(HV(ref_point=np.array([1.0, 1.0]))(scaled)) if len(scaled) else 0.0


def test_job_progress_history_and_fronts(client: httpx.Client, done_job: dict) -> None:
    jid = done_job["id"]
    assert done_job["generation"] == 6 and done_job["generations_total"] == 6
    assert done_job["evaluations_done"] == 72 and done_job["evaluations_per_s"] > 0
    assert done_job["objective_names"] == ["f1", "f2"] and done_job["spec"]["seed"] == 7

    hist = client.get(f"/api/jobs/{jid}/history").json()
    gens = hist["generations"]
    assert [g["generation"] for g in gens] == [1, 2, 3, 4, 5, 6]
    assert [g["evaluations"] for g in gens] == [12, 24, 36, 48, 60, 72]
    assert all(g["evaluations_in_generation"] == 12 for g in gens)
    assert hist["hypervolume_reference"]["reference"] == [1.1, 11.0]
    assert [g["genomes_retained"] for g in gens] == [True, True, False, True, False, True]
    for g in gens:
        pop = client.get(f"/api/jobs/{jid}/generations/{g['generation']}").json()
        F = np.array(pop["objectives"])
        assert F.shape == (12, 2) and pop["size"] == 12
        assert math.isclose(g["hypervolume"], _hv(F), rel_tol=1e-12)
        assert pop["hypervolume"] == g["hypervolume"]
        for j, name in enumerate(["f1", "f2"]):
            v = np.sort(F[:, j])
            stats = g["objectives"][name]
            assert stats["best"] == v[0]
            assert math.isclose(stats["top10"], v[:2].mean()) and math.isclose(stats["top20"], v[:3].mean())
            assert math.isclose(stats["top50"], v[:6].mean())
        assert g["wall_s"] is not None and g["wall_s"] >= 0
    assert done_job["hypervolume"] == gens[-1]["hypervolume"] and 0 < gens[-1]["hypervolume"] < 1
    assert [g["generation"] for g in client.get(f"/api/jobs/{jid}/history?since=5").json()["generations"]] == [5, 6]
    assert client.get(f"/api/jobs/{jid}/history?since=5").json()["generations"][0]["evaluations_in_generation"] == 12

    front = client.get(f"/api/jobs/{jid}/pareto").json()
    latest = client.get(f"/api/jobs/{jid}/generations/6").json()
    assert front["generation"] == 6 and front["size"] >= 1 and set(front["rank"]) == {0}
    assert front["positions"] == [i for i, r in enumerate(latest["rank"]) if r == 0]
    assert front["objectives"] == [latest["objectives"][i] for i in front["positions"]]
    F = np.array(front["objectives"])
    assert not any(np.all(a <= b) and np.any(a < b) for a in F for b in F)  # mutually non-dominated
    assert client.get(f"/api/jobs/{jid}/pareto?generation=2").json()["generation"] == 2

    # an individual: its genome and objectives are the population's, at full precision
    k = 0
    o = front["origin"][k]
    ind = client.get(f"/api/jobs/{jid}/individuals/{o['generation']}/{o['index']}").json()
    assert ind["status"] == "done" and ind["feasible"] is True and ind["attempts"] == 1
    assert ind["genome"] == front["genomes"][k] and len(ind["genome"]) == 30
    assert [ind["objectives"]["f1"], ind["objectives"]["f2"]] == front["objectives"][k]


def test_pruned_genomes_name_the_retention_policy(client: httpx.Client, done_job: dict) -> None:
    jid = done_job["id"]
    pop = client.get(f"/api/jobs/{jid}/generations/3").json()
    assert pop["genomes"] is None and pop["genomes_retained"] is False
    assert len(pop["objectives"]) == 12  # objectives remain
    assert "retention policy" in pop["genome_note"] and "keep_every_k=2" in pop["genome_note"]
    r = client.get(f"/api/jobs/{jid}/generations/3/genomes")
    assert r.status_code == 404 and "retention policy" in r.json()["detail"] and "keep_every_k=2" in r.json()["detail"]
    kept = client.get(f"/api/jobs/{jid}/generations/4/genomes")
    assert kept.status_code == 200 and np.array(kept.json()["genomes"]).shape == (12, 30)


def test_genomes_can_be_left_out_selected_by_column_and_paged(client: httpx.Client, done_job: dict) -> None:
    """`genomes=false`, `genes=` and the genomes endpoint's pages give exactly the parts of the full
    answer (the dashboard reads thesis-sized generations through them), retained or pruned."""
    jid = done_job["id"]
    hist = {g["generation"]: g for g in client.get(f"/api/jobs/{jid}/history").json()["generations"]}
    cols = [2, 0, 5, 6, 7, 29]
    for gen in range(1, 7):
        for route in (f"/api/jobs/{jid}/generations/{gen}?", f"/api/jobs/{jid}/pareto?generation={gen}&"):
            full = client.get(route).json()
            light = client.get(route + "genomes=false").json()
            picked = client.get(route + "genes=2,0,5-7,29").json()
            same = {k: v for k, v in full.items() if k not in ("genomes", "genome_note", "gene_indices")}
            assert {k: light[k] for k in same} == same and {k: picked[k] for k in same} == same
            assert light["genomes"] is None and light["genomes_retained"] == full["genomes_retained"]
            if "pareto" not in route:
                assert full["genomes_retained"] == hist[gen]["genomes_retained"]
            if full["genomes"] is None:
                assert picked["genomes"] is None and "retention policy" in light["genome_note"]
                continue
            assert "genomes=false" in light["genome_note"]
            assert picked["gene_indices"] == cols and full["gene_indices"] is None
            assert picked["genomes"] == [[row[i] for i in cols] for row in full["genomes"]]
    assert client.get(f"/api/jobs/{jid}/pareto?generation=3").json()["genomes"] is not None  # kept front

    whole = client.get(f"/api/jobs/{jid}/generations/4/genomes").json()
    assert whole["offset"] == 0 and whole["total"] == 12 and len(whole["genomes"]) == 12
    pages = [client.get(f"/api/jobs/{jid}/generations/4/genomes?offset={o}&limit=5").json() for o in (0, 5, 10)]
    assert [len(p["genomes"]) for p in pages] == [5, 5, 2] and all(p["total"] == 12 for p in pages)
    assert [row for p in pages for row in p["genomes"]] == whole["genomes"]
    page = client.get(f"/api/jobs/{jid}/generations/4/genomes?offset=3&limit=4&genes=29,1").json()
    assert page["gene_indices"] == [29, 1] and page["genomes"] == [[r[29], r[1]] for r in whole["genomes"][3:7]]
    past = client.get(f"/api/jobs/{jid}/generations/4/genomes?offset=12").json()
    assert past["genomes"] == [] and past["total"] == 12
    assert client.get(f"/api/jobs/{jid}/generations/3/genomes?offset=0&limit=2").status_code == 404  # pruned


@pytest.mark.parametrize(
    ("query", "words"),
    [("genes=30", "gene index 30 is out of range"), ("genes=5-2", "gene range 5-2 is empty"),
     ("genes=a", "genes"), ("genes=1,,2", "genes"), ("genes=", "genes"), ("genomes=maybe", "genomes")],
)
def test_bad_genome_selections_are_422_naming_the_parameter(
    client: httpx.Client, done_job: dict, query: str, words: str
) -> None:
    jid = done_job["id"]
    routes = (f"/api/jobs/{jid}/generations/6?", f"/api/jobs/{jid}/pareto?", f"/api/jobs/{jid}/generations/6/genomes?")
    for route in routes:
        if "genomes=" in query and route.endswith("/genomes?"):
            continue  # the genomes endpoint has no `genomes` switch
        r = client.get(route + query)
        assert r.status_code == 422 and words in r.json()["detail"], (route, r.text)
    for bad in ("offset=-1", "limit=0"):
        r = client.get(f"/api/jobs/{jid}/generations/6/genomes?{bad}")
        assert r.status_code == 422 and bad.split("=")[0] in r.json()["detail"]


def test_exports_agree_with_the_api(client: httpx.Client, done_job: dict) -> None:
    jid = done_job["id"]
    r = client.get(f"/api/jobs/{jid}/export", params={"format": "csv"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert f"catgait-job-{jid}.csv" in r.headers["content-disposition"]
    rows = list(csv.DictReader(io.StringIO(r.text)))
    assert len(rows) == 72
    g6 = client.get(f"/api/jobs/{jid}/generations/6").json()
    mine = [row for row in rows if row["generation"] == "6"]
    assert [[float(row["f_f1"]), float(row["f_f2"])] for row in mine] == g6["objectives"]
    assert [[float(row[f"x_x{i}"]) for i in range(30)] for row in mine] == g6["genomes"]
    assert all(row["x_x0"] == "" for row in rows if row["generation"] in ("3", "5"))

    doc = client.get(f"/api/jobs/{jid}/export", params={"format": "json"}).json()
    assert doc["job"]["id"] == jid and len(doc["generations"]) == 6
    assert doc["generations"][5]["objectives"] == g6["objectives"] and doc["generations"][2]["genomes"] is None
    assert len(doc["archive"]["keys"]) >= 1

    z = np.load(io.BytesIO(client.get(f"/api/jobs/{jid}/export", params={"format": "npz"}).content), allow_pickle=False)
    assert z["F"].shape == (72, 2) and z["F"][-12:].tolist() == g6["objectives"]
    assert z["X"].shape == (48, 30) and z["X_row"].shape == (48,)  # generations 1, 2, 4, 6 kept
    assert z["X"][z["X_row"] >= 60].tolist() == g6["genomes"]
    assert list(z["objective_names"]) == ["f1", "f2"] and json.loads(str(z["job_json"]))["id"] == jid


def test_pause_resume_cancel_and_illegal_transitions(client: httpx.Client, done_job: dict) -> None:
    slow = {"problem": "zdt1", "pop_size": 8, "generations": 10_000, "seed": 1, "problem_config": {"eval_delay": 0.02}}
    jid = client.post("/api/jobs", json=slow).json()["id"]
    wait_for(client, jid, ("running",))
    assert client.post(f"/api/jobs/{jid}/pause").json()["status"] == "paused"
    assert client.post(f"/api/jobs/{jid}/pause").json()["status"] == "paused"  # idempotent
    paused = wait_for(client, jid, ("paused",))
    assert client.post(f"/api/jobs/{jid}/resume").json()["status"] in ("queued", "running")
    wait_for(client, jid, ("running",))
    cancelled = client.post(f"/api/jobs/{jid}/cancel").json()
    assert cancelled["status"] == "cancelled" and cancelled["generation"] >= paused["generation"]
    r = client.post(f"/api/jobs/{jid}/resume")
    assert r.status_code == 409 and r.json()["detail"] == f"cannot resume job {jid}: it is cancelled"
    r = client.post(f"/api/jobs/{jid}/pause")
    assert r.status_code == 409 and "cancelled" in r.json()["detail"]
    after = client.get(f"/api/jobs/{jid}").json()
    assert after["status"] == "cancelled" and after["finished_at"] == cancelled["finished_at"]
    r = client.post(f"/api/jobs/{done_job['id']}/pause")
    assert r.status_code == 409 and "completed" in r.json()["detail"]
    assert client.get(f"/api/jobs/{done_job['id']}").json()["status"] == "completed"


def test_pagination_newest_first(client: httpx.Client, done_job: dict) -> None:
    ids = [
        client.post("/api/jobs", json={"problem": "zdt2", "pop_size": 4, "generations": 1, "seed": i}).json()["id"]
        for i in range(3)
    ]
    total = client.get("/api/jobs").json()["total"]
    assert total >= 5
    seen: list[int] = []
    for offset in range(0, total, 2):
        page = client.get("/api/jobs", params={"limit": 2, "offset": offset}).json()
        assert page["total"] == total and page["limit"] == 2 and page["offset"] == offset
        seen += [j["id"] for j in page["items"]]
    assert seen == sorted(seen, reverse=True) and len(seen) == len(set(seen)) == total
    assert seen[:3] == ids[::-1]
    completed = client.get("/api/jobs", params={"status": "completed"}).json()
    assert done_job["id"] in [j["id"] for j in completed["items"]]
    assert all(j["status"] == "completed" for j in completed["items"])


def test_metrics_and_no_cors_by_default(client: httpx.Client, done_job: dict) -> None:
    r = client.get("/metrics", headers={"Origin": "http://evil.example"})
    assert r.headers["content-type"].startswith("text/plain") and "access-control-allow-origin" not in r.headers
    samples = {}
    for line in r.text.splitlines():
        if line.startswith("#"):
            assert line.startswith(("# HELP catgait_", "# TYPE catgait_"))
            continue
        name, value = line.rsplit(" ", 1)
        samples[name] = float(value)
    assert samples['catgait_jobs{status="completed"}'] >= 1
    assert samples["catgait_evaluations_total"] >= 72
    assert samples['catgait_evaluation_results{status="done"}'] >= 72
    assert samples["catgait_evaluation_failures_total"] == 0
    assert samples["catgait_generations_committed_total"] >= 6
