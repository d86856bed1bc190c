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
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import psycopg
import pytest

from tests.service.conftest import _drop, _pg_available, _pg_state, _pg_url, create_pg_database
from tests.service.helpers import reference_run

pytestmark = [pytest.mark.slow, pytest.mark.postgres, pytest.mark.timeout(300)]

BIN = Path(sys.executable).parent
REPO = Path(__file__).resolve().parents[2]
LEASE_S = 3.0
API_TOKEN = "failover-test-token"
SPEC = {
    "problem": "fixed-speed",
    "pop_size": 8,
    "generations": 10,
    "seed": 20240611,
    "trial_seconds": 1.0,
    "seed_with_reference": True,
    "keep_every_k": 1,  # every generation's genomes stay, so every population can be compared
}
# The GCS declares a node dead after ~1.5 s instead of Ray's default ~30 s (as tests/workers do).
FAST_HEALTH_CHECKS = {
    "health_check_initial_delay_ms": 0,
    "health_check_period_ms": 500,
    "health_check_timeout_ms": 500,
    "health_check_failure_threshold": 3,
}


# ------------------------------------------------------------------------------------ processes


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stat(pid: int) -> tuple[str, int] | None:
    """(state, session id) of a process, None if it is gone."""
    try:
        raw = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = raw[raw.rindex(")") + 2 :].split()  # after "pid (comm) "
    return fields[0], int(fields[3])


def session_pids(sid: int) -> set[int]:
    """Live processes of session `sid`: a node's raylet, agents and worker processes all stay in it."""
    pids = set()
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            st = _stat(int(entry))
            if st is not None and st[1] == sid and st[0] != "Z":
                pids.add(int(entry))
    return pids


def kill_session(sid: int, timeout_s: float = 20.0) -> None:
    """SIGKILL every process of a session this test started and wait until none is left."""
    deadline = time.monotonic() + timeout_s
    while pids := session_pids(sid):
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        assert time.monotonic() < deadline, f"session {sid} still has processes {pids}"
        time.sleep(0.05)


@dataclass
class Fleet:
    """The processes of the test, one session each; `stop()` kills them all (idempotent)."""

    log_dir: Path
    temp_dirs: list[str] = field(default_factory=list)
    procs: dict[str, subprocess.Popen] = field(default_factory=dict)
    alive: set[str] = field(default_factory=set)  # names whose exit would be a failure

    def start(self, name: str, cmd: list[str], env: dict[str, str], *, daemon: bool = True) -> subprocess.Popen:
        with open(self.log_dir / f"{name}.log", "wb") as out:
            proc = subprocess.Popen(
                cmd, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=REPO, start_new_session=True
            )
        self.procs[name] = proc
        if daemon:
            self.alive.add(name)
        return proc

    def log(self, name: str) -> str:
        path = self.log_dir / f"{name}.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def logs(self) -> str:
        return "\n".join(f"--- {n} (exit {p.poll()}) ---\n{self.log(n)[-2500:]}" for n, p in self.procs.items())

    def kill(self, name: str) -> None:
        self.alive.discard(name)
        proc = self.procs[name]
        kill_session(proc.pid)
        proc.wait(timeout=10)

    def stop(self) -> None:
        for name in sorted(self.procs, key=lambda n: not n.startswith("coord")):  # drivers before nodes
            self.kill(name)
        for d in self.temp_dirs:
            shutil.rmtree(d, ignore_errors=True)
        self.temp_dirs.clear()


def wait_for(what: str, cond: Callable[[], Any], fleet: Fleet, timeout_s: float, every_s: float = 0.05) -> Any:
    """Poll `cond` until it returns something truthy; fail with every log if it never does."""
    deadline = time.monotonic() + timeout_s
    while True:
        value = cond()
        if value:
            return value
        for name in fleet.alive:
            assert fleet.procs[name].poll() is None, f"{name} exited while waiting for {what}\n{fleet.logs()}"
        assert time.monotonic() < deadline, f"timed out after {timeout_s:g} s waiting for {what}\n{fleet.logs()}"
        time.sleep(every_s)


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


def _base_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "CATGAIT_"))}
    env.update(PYTHONUNBUFFERED="1", RAY_USAGE_STATS_ENABLED="0")
    return env


def _ray_temp_dir(fleet: Fleet, prefix: str) -> str:
    path = tempfile.mkdtemp(prefix=prefix, dir="/tmp")  # short: Ray's unix sockets live under it
    fleet.temp_dirs.append(path)
    os.makedirs(os.path.join(path, "ray"))  # $RAY_TMPDIR/ray replaces /tmp/ray
    return path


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
    head_dir = _ray_temp_dir(fleet, "cfh")
    token_path = os.path.join(head_dir, "auth_token")
    fd = os.open(token_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(secrets.token_hex(32))
    gcs_port = free_port()
    head_addr = f"127.0.0.1:{gcs_port}"
    ray_env = {**_base_env(), "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": token_path, "RAY_TMPDIR": head_dir}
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
    node_dir = _ray_temp_dir(fleet, "cfn")
    node_env = {
        **_base_env(),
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
        {**_base_env(), "RAY_TMPDIR": head_dir, "HOME": str(fleet.log_dir / "home")},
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
