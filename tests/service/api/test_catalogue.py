"""Discoverability: the problem catalogue (options, objectives, constraints) and the status machine
come from the API, match what the server accepts and does, and reach the CLI (`catgait problems`,
`submit --config` with a wrong key) as clean lines."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator

import httpx
import pytest

from catgait_core.problems.registry import PROBLEM_NAMES, make_problem
from tests.service.api.conftest import Server, start_server
from tests.service.helpers import REPO

pytestmark = pytest.mark.timeout(300)


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    tmp = tmp_path_factory.mktemp("catalogue")
    s = start_server(["--db", f"sqlite:///{tmp / 'c.sqlite'}", "--evaluator", "serial"], cwd=tmp)
    yield s
    s.stop()
    assert "Traceback" not in s.output(), s.output()[-3000:]


def cli(server: Server, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "service.cli", *args, "--server", server.url], capture_output=True,
                          text=True, timeout=120, cwd=str(REPO), env={**os.environ, "PYTHONPATH": str(REPO)})


def test_every_listed_option_is_accepted_and_nothing_else(server: Server) -> None:
    # the first full catalogue builds cpg-gru, which imports PyTorch: seconds on a loaded machine
    catalogue = {p["name"]: p for p in httpx.get(f"{server.url}/api/problems", timeout=60).json()}
    assert sorted(catalogue) == sorted(PROBLEM_NAMES)
    with httpx.Client(base_url=server.url) as c:
        for name, p in catalogue.items():
            problem = make_problem(name)
            d = problem.describe()
            assert [o["name"] for o in p["objectives"]] == d["objective_names"]
            assert [c_["name"] for c_ in p["constraints"]] == d["constraint_names"]
            assert p["n_var"] == problem.n_var
            assert all(o["meaning"] and o["meaning"] != "undocumented" for o in p["options"]), p["options"]
            for o in p["options"]:
                if o["name"] in ("period_model", "init_genome"):
                    continue  # need each other's shapes; checked by the cpg tests
                field = o["job_field"]  # trial_seconds: the job field that sets this option
                given = {field: o["default"]} if field else {"problem_config": {o["name"]: o["default"]}}
                spec = {"problem": name, "pop_size": 4, "generations": 1, **given}
                r = c.post("/api/jobs", json=spec)
                assert r.status_code == 201, (name, o, r.text)
                assert c.post(f"/api/jobs/{r.json()['id']}/cancel").status_code == 200
                if o["name"] in d["config"] and o["name"] != "sim":
                    assert d["config"][o["name"]] == o["default"], (name, o)
            r = c.post("/api/jobs", json={"problem": name, "problem_config": {"no_such_key": 1}})
            assert r.status_code == 422, r.text
            detail = r.json()["detail"]
            assert "no_such_key" in detail and all(o["name"] in detail for o in p["options"]), detail
    fixed = catalogue["fixed-speed"]
    sim = next(o for o in fixed["options"] if o["name"] == "sim")
    assert sim["default"] == make_problem("fixed-speed").describe()["config"]["sim"]  # incl. force_limit
    speed = next(o for o in fixed["objectives"] if o["name"] == "speed")
    assert speed["display_sign"] == -1 and speed["unit"] == "m/s"


def test_status_machine_is_what_the_server_does(server: Server) -> None:
    machine = httpx.get(f"{server.url}/api/job-statuses").json()
    assert set(machine["terminal"]) <= set(machine["statuses"])
    with httpx.Client(base_url=server.url) as c:
        for t in machine["transitions"]:
            job = c.post("/api/jobs", json={"problem": "zdt1", "pop_size": 4, "generations": 1}).json()
            c.post(f"/api/jobs/{job['id']}/pause")  # queued -> paused: a state no runner changes
            status = c.get(f"/api/jobs/{job['id']}").json()["status"]
            r = c.post(f"/api/jobs/{job['id']}/{t['action']}")
            if status in t["from_statuses"]:
                assert r.status_code == 200 and r.json()["status"] in (t["to"], "running"), (t, r.text)
            else:
                assert r.status_code in (200, 409), (t, r.text)  # a no-op or refused, never anything else
            c.post(f"/api/jobs/{job['id']}/cancel")


def test_cli_lists_problems_and_names_valid_config_keys(server: Server) -> None:
    r = cli(server, "problems")
    assert r.returncode == 0, r.stderr
    for name in PROBLEM_NAMES:
        assert f"{name}:" in r.stdout
    r = cli(server, "problems", "fixed-speed")
    assert r.returncode == 0 and "max_lateral_drift" in r.stdout and "trial_seconds" in r.stdout, r.stdout
    r = cli(server, "problems", "nope")
    assert r.returncode == 2 and "known: fixed-speed" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = cli(server, "submit", "--problem", "fixed-speed", "--config", "secondz=3")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "secondz" in r.stderr and "valid keys: seconds" in r.stderr and "max_lateral_drift" in r.stderr, r.stderr
    for bad, words in ((["--ask-ahead", "1"], "needs steady_batch"), (["--steady-batch", "4", "--ask-ahead", "2"],
                                                                      "ask_ahead"),
                       (["--steady-batch", "4", "--steady-inflight", "3"], "steady_inflight: at least steady_batch")):
        r = cli(server, "submit", "--problem", "zdt1", *bad)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert words in r.stderr and "Traceback" not in r.stderr, r.stderr
