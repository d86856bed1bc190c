"""Several machines on one: coordinator failover and node loss with real, separate OS processes.

Stands in for the deployment of docs/cluster.md: PostgreSQL (the server on 127.0.0.1:5432, a fresh
database), a Ray head (`ray start --head`, token authentication on), a second Ray node (`catgait
worker --address`, given the token in its environment as a remote machine would be) and two
coordinators (`catgait serve --db ... --ray-address ...` on two ports) sharing the database. A
fixed-speed job is submitted through the REST API; the coordinator that owns it is SIGKILLed
mid-generation; the other takes the job over once the lease (3 s, database clock) has expired; then
the second Ray node is killed outright (every process of it: a lost machine) while the survivor is
using it. The job must still complete with populations bit-identical to an uninterrupted serial run,
and only the evaluations whose results were not stored at the coordinator kill may be dispatched twice.

Every process gets its own session, so each "machine" is killed or cleaned up as a whole (Ray's
worker processes change their process group, not their session). Ray gets a private short temp dir
and free ports, so nothing here meets another Ray on this machine.
"""

from __future__ import annotations

import io
import json
import os
import secrets
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psycopg
import pytest

from tests.cluster.fleet import (
    API_TOKEN,
    BIN,
    FAST_HEALTH_CHECKS,
    LEASE_S,
    SPEC,
    Fleet,
    base_env,
    free_port,
    ray_temp_dir,
    session_pids,
    wait_for,
)
from tests.service.conftest import _drop, _pg_available, _pg_state, _pg_url, create_pg_database
from tests.service.helpers import reference_run

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.timeout(300)]


# -------------------------------------------------------------------------------------- fixtures


@pytest.fixture
def pg_url() -> Iterator[str]:
    """A fresh PostgreSQL database, migrated once here (two coordinators starting together would race
    to create an empty schema), dropped afterwards."""
    from service.storage.engine import dispose_engines
    from service.storage.migrate import upgrade

    if not _pg_available():
        pytest.skip(f"PostgreSQL unreachable: {_pg_state.get('why')}")
    name = create_pg_database(migrated=False)
    try:
        upgrade(_pg_url(name))
        dispose_engines()
        yield _pg_url(name)
    finally:
        dispose_engines()
        _drop(name)


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[Fleet]:
    f = Fleet(log_dir=tmp_path)
    try:
        yield f
    finally:
        f.stop()


# ------------------------------------------------------------------------------------------ test


def _job(db: psycopg.Connection, job_id: int) -> dict[str, Any]:
    row = db.execute(
        "SELECT status, lease_owner, lease_expires_at, generations_done, claims, error,"
        " extract(epoch from clock_timestamp())::float8 FROM jobs WHERE id = %s",
        (job_id,),
    ).fetchone()
    keys = ("status", "owner", "expires_at", "gens", "claims", "error", "db_now")
    return dict(zip(keys, row, strict=True))


def _evaluations(db: psycopg.Connection, job_id: int) -> list[dict[str, Any]]:
    rows = db.execute(
        "SELECT gen, idx, status, dispatches, attempts, dispatched_at, finished_at, worker"
        " FROM evaluations WHERE job_id = %s ORDER BY gen, idx",
        (job_id,),
    ).fetchall()
    keys = ("gen", "idx", "status", "dispatches", "attempts", "dispatched_at", "finished_at", "worker")
    return [dict(zip(keys, r, strict=True)) for r in rows]


def _pid(worker: str | None) -> int | None:
    return int(worker.rsplit(":", 1)[1]) if worker and worker.rsplit(":", 1)[-1].isdigit() else None


def test_coordinator_failover_and_node_loss_give_the_uninterrupted_result(pg_url: str, fleet: Fleet) -> None:
    # ---- Ray head: token authentication, private temp dir, every port chosen free
    head_dir = ray_temp_dir(fleet, "cfh")
    token_path = os.path.join(head_dir, "auth_token")
    fd = os.open(token_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))
    gcs_port = free_port()
    head_addr = f"127.0.0.1:{gcs_port}"
    ray_env = {**base_env(), "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": token_path, "RAY_TMPDIR": head_dir}
    ports = {
        flag: str(free_port())
        for flag in (
            "--node-manager-port",
            "--object-manager-port",
            "--ray-client-server-port",
            "--dashboard-port",
            "--dashboard-agent-listen-port",
            "--dashboard-agent-grpc-port",
            "--runtime-env-agent-port",
            "--metrics-export-port",
        )
    }
    fleet.start(
        "ray-head",
        [
            str(BIN / "ray"),
            "start",
            "--head",
            "--block",
            "--node-ip-address",
            "127.0.0.1",
            "--port",
            str(gcs_port),
            *[a for kv in ports.items() for a in kv],
            "--min-worker-port",
            "0",
            "--max-worker-port",
            "0",
            "--num-cpus",
            "1",
            "--object-store-memory",
            str(100 << 20),
            "--include-dashboard",
            "false",
            "--temp-dir",
            head_dir,
            "--disable-usage-stats",
            "--system-config",
            json.dumps(FAST_HEALTH_CHECKS),
        ],
        ray_env,
    )
    wait_for("the Ray head", lambda: "Ray runtime started" in fleet.log("ray-head"), fleet, 90, 0.2)

    # ---- second machine: `catgait worker`, its own temp dir, the token copied into its environment
    node_dir = ray_temp_dir(fleet, "cfn")
    node_env = {
        **base_env(),
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": Path(token_path).read_text(),
        "RAY_TMPDIR": node_dir,
    }
    node = fleet.start(
        "ray-node",
        [str(BIN / "catgait"), "worker", "--address", head_addr, "--cpus", "1", "--temp-dir", node_dir],
        node_env,
    )

    # ---- two coordinators on the head machine, one database, short lease
    coord_env = {
        **ray_env,
        "CATGAIT_LEASE_SECONDS": str(LEASE_S),
        "CATGAIT_HEARTBEAT_SECONDS": "1",
        "CATGAIT_POLL_SECONDS": "0.2",
        "CATGAIT_API_TOKEN": API_TOKEN,
    }
    coords = {}
    for name in ("coord-a", "coord-b"):
        port = free_port()
        fleet.start(
            name,
            [
                str(BIN / "catgait"),
                "serve",
                "--db",
                pg_url,
                "--ray-address",
                head_addr,
                "--host",
                "127.0.0.1",
                "--port",
                str(port),
            ],
            {**coord_env, "CATGAIT_RUNNER_ID": name},
        )
        coords[name] = f"http://127.0.0.1:{port}"
    # a client without the token is refused by the cluster (auth is really on)
    (fleet.log_dir / "home").mkdir()  # no ~/.ray/auth_token either
    no_token = fleet.start(
        "ray-status-without-token",
        [str(BIN / "ray"), "status", "--address", head_addr],
        {**base_env(), "RAY_TMPDIR": head_dir, "HOME": str(fleet.log_dir / "home")},
        daemon=False,
    )

    def healthy(url: str) -> bool:
        try:
            return httpx.get(f"{url}/healthz", timeout=2).status_code == 200
        except httpx.HTTPError:
            return False

    wait_for("the second Ray node", lambda: "Ray runtime started" in fleet.log("ray-node"), fleet, 90, 0.2)
    for name, url in coords.items():
        wait_for(f"{name} to serve", lambda url=url: healthy(url), fleet, 90, 0.2)
    wait_for("`ray status` without the token to end", lambda: no_token.poll() is not None, fleet, 60, 0.2)
    refused = fleet.log("ray-status-without-token")
    assert no_token.returncode != 0 and "InvalidAuthToken" in refused, refused[-2000:]

    # ---- submit through the REST API (mutations need the bearer token)
    api_a = coords["coord-a"]
    assert httpx.post(f"{api_a}/api/jobs", json=SPEC, timeout=30).status_code == 401
    r = httpx.post(f"{api_a}/api/jobs", json=SPEC, headers={"Authorization": f"Bearer {API_TOKEN}"}, timeout=30)
    assert r.status_code == 201, r.text
    job_id = r.json()["id"]
    gens_total = SPEC["generations"]

    with psycopg.connect(pg_url.replace("postgresql+psycopg://", "postgresql://"), autocommit=True) as db:
        owners: list[str] = []

        def watch() -> dict[str, Any]:
            job = _job(db, job_id)
            if job["owner"] and (not owners or owners[-1] != job["owner"]):
                owners.append(job["owner"])
            assert job["status"] not in ("failed", "cancelled"), f"{job}\n{fleet.logs()}"
            return job

        def mid_generation() -> dict[str, Any] | None:
            """Generation 2 committed, the next one partly evaluated: the moment to kill the owner."""
            job = watch()
            pending = [e for e in _evaluations(db, job_id) if e["gen"] == job["gens"] + 1]
            done = sum(e["status"] != "pending" for e in pending)
            return job if job["gens"] >= 2 and done >= 1 and len(pending) - done >= 3 else None

        # ---- SIGKILL the coordinator that owns the job (its whole session; Ray's processes are not in it)
        before = wait_for("the owner to be mid-generation", mid_generation, fleet, 120, 0.02)
        owner = before["owner"]
        survivor = next(n for n in coords if n != owner)
        fleet.kill(owner)
        after_kill = _job(db, job_id)
        unstored = {(e["gen"], e["idx"]) for e in _evaluations(db, job_id) if e["status"] == "pending"}
        assert unstored, "the kill was meant to land mid-generation"
        assert owners == [owner], f"the lease changed hands while its owner was alive: {owners}"

        # ---- the survivor claims it only after the lease has expired, and uses both nodes
        def survivor_used_node2() -> set[int] | None:
            job = watch()
            assert job["gens"] < gens_total, "the job finished before the second node could be stopped"
            node_pids = session_pids(node.pid)
            evs = _evaluations(db, job_id)
            pending = [e for e in evs if e["gen"] == job["gens"] + 1 and e["status"] == "pending"]
            on_node2 = [
                e
                for e in evs
                if e["finished_at"] and e["finished_at"] > after_kill["db_now"] and _pid(e["worker"]) in node_pids
            ]
            return node_pids if job["owner"] == survivor and on_node2 and len(pending) >= 2 else None

        node_pids = wait_for("the survivor to evaluate on the second node", survivor_used_node2, fleet, 120, 0.02)

        # ---- lose the second machine: every process of its session at once, no goodbye
        fleet.kill("ray-node")
        node_lost = _job(db, job_id)
        assert node_lost["gens"] < gens_total and node_lost["status"] == "running"

        final = wait_for(
            "the job to complete", lambda: watch()["status"] == "completed" and _job(db, job_id), fleet, 150, 0.1
        )
        evaluations = _evaluations(db, job_id)

    export = httpx.get(f"{coords[survivor]}/api/jobs/{job_id}/export", params={"format": "npz"}, timeout=60)
    assert export.status_code == 200, export.text
    fleet.stop()  # free the CPUs for the reference run

    # exactly one takeover, no overlap
    assert owners == [owner, survivor] and final["claims"] == 2, (owners, final)
    redone = {(e["gen"], e["idx"]) for e in evaluations if e["dispatches"] > 1}
    assert redone == unstored, f"only evaluations without a stored result at the kill may run twice: {redone}"
    assert all(e["dispatched_at"] >= after_kill["expires_at"] for e in evaluations if e["dispatches"] > 1)
    assert len(evaluations) == SPEC["pop_size"] * gens_total and all(e["status"] == "done" for e in evaluations)
    # the rest of the run after the node loss happened on the head's CPU only
    after_loss = [e for e in evaluations if e["finished_at"] > node_lost["db_now"]]
    assert after_loss and all(_pid(e["worker"]) not in node_pids for e in after_loss)

    retried = sum(e["attempts"] > 1 for e in evaluations)
    print(
        f"\n{owner} SIGKILLed in generation {before['gens'] + 1} with {len(unstored)} result(s) not stored; "
        f"{survivor} took over; the second node was lost in generation {node_lost['gens'] + 1}; "
        f"{retried} evaluation(s) retried by the evaluator after the node loss"
    )

    # every committed population bit-identical to an uninterrupted serial run of the same spec
    npz = np.load(io.BytesIO(export.content))
    ref = reference_run(SPEC)
    assert sorted(set(npz["generation"].tolist())) == list(range(1, gens_total + 1))
    assert npz["X_row"].tolist() == list(range(len(npz["generation"])))
    for state in ref:
        rows = npz["generation"] == state.gen
        assert npz["F"][rows].tobytes() == state.F.tobytes(), f"objectives differ at generation {state.gen}"
        assert npz["X"][rows].tobytes() == state.X.tobytes(), f"genomes differ at generation {state.gen}"
