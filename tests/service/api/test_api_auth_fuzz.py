"""With CATGAIT_API_TOKEN set: mutating calls without the right bearer token are 401 and change
nothing; then schemathesis fuzzes the live OpenAPI document (bounded examples and time) and must find
no server error, no undocumented status or content type, no response off its schema, and no
mutating operation that ignores the missing token. CATGAIT_FUZZ_EXAMPLES / CATGAIT_FUZZ_SEED widen or
vary the search (defaults: 20 examples per operation and phase, a fixed seed)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service.api.conftest import Server, start_server, wait_for

pytestmark = pytest.mark.timeout(400)
TOKEN = "s3cret-token-for-tests"
DASHBOARD_ORIGIN = "http://dashboard.example:9000"
CHECKS = ",".join(
    [
        "not_a_server_error",
        "status_code_conformance",
        "content_type_conformance",
        "response_schema_conformance",
        "negative_data_rejection",
        "ignored_auth",
    ]
)


@pytest.fixture(scope="module")
def server(module_db: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """API only (jobs the fuzzer creates stay queued instead of occupying the CPUs), over a database in
    which a first server with a runner has completed one small job, so fuzzing reaches real results."""
    cwd = tmp_path_factory.mktemp("srv")
    env = {"CATGAIT_API_TOKEN": TOKEN, "CATGAIT_CORS_ORIGINS": f'["{DASHBOARD_ORIGIN}"]'}
    first = start_server(["--db", module_db, "--evaluator", "serial"], cwd=cwd, env=env)
    try:
        auth = {"Authorization": f"Bearer {TOKEN}"}
        with httpx.Client(base_url=first.url, headers=auth, timeout=30) as c:
            r = c.post("/api/jobs", json={"problem": "zdt1", "pop_size": 8, "generations": 3, "seed": 5})
            assert r.status_code == 201, r.text
            wait_for(c, r.json()["id"], ("completed",))
    finally:
        first.stop()
    s = start_server(["--db", module_db, "--no-runner"], cwd=cwd, env=env)
    yield s
    s.stop()
    for log in (first.output(), s.output()):
        assert "Traceback" not in log, log[-4000:]


def _total(url: str) -> int:
    return httpx.get(f"{url}/api/jobs").json()["total"]


@pytest.mark.parametrize(
    "headers",
    [
        {},
        {"Authorization": "Bearer wrong"},
        {"Authorization": f"Basic {TOKEN}"},
        {"Authorization": TOKEN},
        {"Authorization": f"Bearer {TOKEN}x"},
        {"Authorization": "Bearer"},
    ],
    ids=["none", "wrong", "basic", "bare", "longer", "empty"],
)
def test_mutating_calls_need_the_token(server: Server, headers: dict[str, str]) -> None:
    url = server.url
    before = _total(url)
    r = httpx.post(f"{url}/api/jobs", json={"problem": "zdt1", "pop_size": 8, "generations": 2}, headers=headers)
    assert r.status_code == 401 and "bearer token" in r.json()["detail"] and r.headers["www-authenticate"] == "Bearer"
    bad = httpx.post(f"{url}/api/jobs", json={"problem": "nope", "x": 1}, headers=headers)
    assert bad.status_code == 401  # authentication comes before validation: nothing is revealed
    for action in ("pause", "resume", "cancel"):
        assert httpx.post(f"{url}/api/jobs/1/{action}", headers=headers).status_code == 401
    assert _total(url) == before


def test_the_token_is_accepted_and_reads_stay_open(server: Server) -> None:
    url = server.url
    auth = {"Authorization": f"Bearer {TOKEN}"}
    r = httpx.post(
        f"{url}/api/jobs", json={"problem": "zdt1", "pop_size": 8, "generations": 2, "seed": 3}, headers=auth
    )
    assert r.status_code == 201, r.text
    jid = r.json()["id"]
    assert httpx.get(f"{url}/api/jobs/{jid}").json()["status"] == "queued"  # no token needed to read
    assert httpx.post(f"{url}/api/jobs/{jid}/cancel").status_code == 401
    assert httpx.get(f"{url}/api/jobs/{jid}").json()["status"] == "queued"
    assert httpx.post(f"{url}/api/jobs/{jid}/cancel", headers=auth).json()["status"] == "cancelled"


# the completed job (id 1, generations 1-3, 8 individuals) is offered often, random ids the rest of the time
ST_CONFIG = """
[dictionaries.job_ids]
values = [1]
[dictionaries.generations]
values = [1, 2, 3]
[dictionaries.indices]
values = [0, 3, 7]
[parameters]
"path.job_id" = { dictionary = "job_ids", probability = 0.7 }
"path.generation" = { dictionary = "generations", probability = 0.7 }
"query.generation" = { dictionary = "generations", probability = 0.5 }
"path.index" = { dictionary = "indices", probability = 0.7 }
"""


def test_cors_only_for_the_configured_origin(server: Server) -> None:
    pre = {"Access-Control-Request-Method": "POST", "Access-Control-Request-Headers": "authorization,content-type"}
    ok = httpx.options(f"{server.url}/api/jobs", headers={"Origin": DASHBOARD_ORIGIN, **pre})
    assert ok.status_code == 200 and ok.headers["access-control-allow-origin"] == DASHBOARD_ORIGIN
    assert "authorization" in ok.headers["access-control-allow-headers"].lower()
    other = httpx.get(f"{server.url}/api/jobs", headers={"Origin": "http://evil.example"})
    assert other.status_code == 200 and "access-control-allow-origin" not in other.headers


def test_schemathesis_finds_no_errors(server: Server, tmp_path: Path) -> None:
    (tmp_path / "schemathesis.toml").write_text(ST_CONFIG)
    st = Path(sys.executable).with_name("st")
    cmd = [
        str(st), "run", f"{server.url}/openapi.json",
        "--header", f"Authorization: Bearer {TOKEN}",
        "--checks", CHECKS,
        "--max-examples", os.environ.get("CATGAIT_FUZZ_EXAMPLES", "20"),
        "--seed", os.environ.get("CATGAIT_FUZZ_SEED", "20261213"),
        "--phases", "examples,coverage,fuzzing",
        "--request-timeout", "30", "--no-color", "--workers", "1",
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-8000:]
    assert "Selected: " in out and "failure" not in out.lower().replace("no failures", ""), out[-3000:]
