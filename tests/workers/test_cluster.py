"""Connecting to Ray: a private local Ray leaves no files outside its temp dir; `catgait worker` joins a head.

The local-Ray check runs in a child process with its own HOME, so it can tell whether Ray wrote
anything under the home directory (Ray 2.60's default is ~/.ray/auth_token).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import ray

from tests.workers.helpers import assert_identical, local_cluster, wait_until_dead
from workers.base import EvalTask, ProblemSpec
from workers.cluster import ray_start_command
from workers.local import SerialEvaluator
from workers.ray_evaluator import NoWorkersError, RayEvaluator

pytestmark = pytest.mark.timeout(180)

REPO = Path(__file__).resolve().parents[2]

LOCAL_RAY_SCRIPT = textwrap.dedent(
    """
    import json, os, stat, sys
    import ray
    from workers.cluster import connect_ray

    conn = connect_ray(num_cpus=1, worker_niceness=0)

    @ray.remote
    def probe():
        import catgait_core, workers  # the remote worker imports the project
        return {"auth": os.environ.get("RAY_AUTH_MODE"), "tmp": os.environ.get("RAY_TMPDIR"),
                "nice": os.getpriority(os.PRIO_PROCESS, 0)}

    token = os.path.join(conn.temp_dir, "auth_token")
    report = {
        "remote": ray.get(probe.remote()),
        "cpus": ray.cluster_resources().get("CPU"),
        "temp_dir": conn.temp_dir,
        "files": sorted(os.listdir(conn.temp_dir)),
        "token_mode": oct(stat.S_IMODE(os.stat(token).st_mode)),
    }
    conn.close()
    report["env_after"] = {k: os.environ.get(k) for k in ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN_PATH", "RAY_TMPDIR")}
    report["temp_dir_exists_after"] = os.path.exists(conn.temp_dir)
    print("REPORT " + json.dumps(report))
    """
)


def test_local_ray_uses_token_auth_and_keeps_every_file_in_its_private_temp_dir(tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    env.update(HOME=str(home), PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-c", LOCAL_RAY_SCRIPT], env=env, cwd=tmp_path, capture_output=True,
                          text=True, timeout=150)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(next(line for line in proc.stdout.splitlines() if line.startswith("REPORT "))[7:])
    assert report["cpus"] == 1
    # worker_niceness=0: workers as nice as this process (Ray's default adds 15; the suite may run under `nice`)
    ours = os.getpriority(os.PRIO_PROCESS, 0)
    assert report["remote"] == {"auth": "token", "tmp": report["temp_dir"], "nice": ours}
    assert "auth_token" in report["files"] and report["token_mode"] == "0o600"
    assert any(f.startswith("session_") for f in report["files"])
    assert list(home.iterdir()) == []  # no ~/.ray, no ~/.cache
    assert report["env_after"] == {"RAY_AUTH_MODE": None, "RAY_AUTH_TOKEN_PATH": None, "RAY_TMPDIR": None}
    assert report["temp_dir_exists_after"] is False


def test_ray_start_command_uses_this_interpreters_ray() -> None:
    cmd = ray_start_command("10.0.0.1:6379", 4, "/tmp/rt")
    assert cmd[0] == str(Path(sys.executable).with_name("ray"))
    assert cmd[1:] == ["start", "--address", "10.0.0.1:6379", "--block", "--num-cpus", "4", "--temp-dir", "/tmp/rt"]
    with pytest.raises(ValueError):
        ray_start_command("h:1", 0)


def _wait_for_cpus(n: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while ray.cluster_resources().get("CPU", 0) != n:
        assert time.monotonic() < deadline, f"cluster CPUs {ray.cluster_resources().get('CPU')}, expected {n}"
        time.sleep(0.25)


def test_catgait_worker_joins_a_head_evaluates_and_stops_on_sigterm() -> None:
    catgait = Path(sys.executable).with_name("catgait")
    spec = ProblemSpec("zdt1", {})
    rng = np.random.default_rng(7)
    tasks = [EvalTask(i, rng.uniform(0, 1, 30)) for i in range(6)]
    with local_cluster(worker_nodes=0) as cluster:
        with RayEvaluator(startup_timeout_s=1.5) as ev, pytest.raises(NoWorkersError, match="cluster CPUs: 0"):
            list(ev.evaluate(spec, tasks))  # a head without CPUs: a clear error, not a hang
        cmd = [str(catgait), "worker", "--address", cluster.cluster.address, "--cpus", "1"]
        proc = subprocess.Popen([*cmd, "--temp-dir", cluster.temp_dir], stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        try:
            _wait_for_cpus(1, timeout_s=60)
            with RayEvaluator() as ev:
                outcomes = list(ev.evaluate(spec, tasks))
                (worker,) = ev.workers()
            assert_identical(outcomes, {o.index: o for o in SerialEvaluator().evaluate(spec, tasks)})
            assert worker["node_id"] != cluster.cluster.head_node.node_id
            proc.send_signal(signal.SIGTERM)
            assert proc.wait(timeout=60) == 0  # a requested stop is a clean exit
            _wait_for_cpus(0, timeout_s=60)  # the node's raylet went with it
            wait_until_dead(worker["pid"])
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_catgait_worker_with_an_unreachable_head_fails_at_once_with_one_line() -> None:
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    catgait = Path(sys.executable).with_name("catgait")
    t0 = time.monotonic()
    proc = subprocess.run([str(catgait), "worker", "--address", f"127.0.0.1:{port}"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"catgait: error: cannot reach the Ray head at 127.0.0.1:{port}: Connection refused"
    assert time.monotonic() - t0 < 30
