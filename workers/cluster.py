"""Connecting to Ray: start a private local Ray, join an existing cluster, or run a worker node.

Ray 2.60 has three habits a service must tame (read from its source, `ray/_private/worker.py` and
`ray/_private/authentication/authentication_token_setup.py`):

- a local `ray.init()` turns on token authentication and writes a fresh token to `~/.ray/auth_token`;
- sessions, sockets and the `ray_current_cluster` address file go under the system temp dir
  (`/tmp/ray`), shared with every other Ray on the machine;
- joining by an explicit address never turns authentication on by itself.

So a local Ray started here keeps token authentication on, but its token lives in the private temp
dir (`RAY_AUTH_TOKEN_PATH`), and `RAY_TMPDIR` plus `_temp_dir` keep every file in that dir: nothing
is written under the home directory or `/tmp/ray`. To join a cluster that uses tokens, set
`RAY_AUTH_MODE=token` and `RAY_AUTH_TOKEN` (or `RAY_AUTH_TOKEN_PATH`) in the environment, as Ray's
own CLI expects; the same variables reach `catgait worker` (`ray start`) unchanged.

Remote workers import `catgait_core` and `workers` from their own Python: on this machine the project
is installed editable in the venv that starts Ray, so no `runtime_env` upload is needed; other nodes
(the docker images) install the same distribution.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import ray

from catgait_core.numerics import PINNED_ENV

# Unix socket paths (temp_dir/session_*/sockets/...) must stay under ~107 characters.
MAX_TEMP_DIR_LEN = 40
_ENV_KEYS = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN_PATH", "RAY_TMPDIR")


@dataclass
class RayConnection:
    """This process's connection to Ray; `close()` undoes exactly what `connect_ray` did."""

    address: str
    started_local: bool
    temp_dir: str | None
    owns_temp_dir: bool = False
    _saved_env: dict[str, str | None] = field(default_factory=dict, repr=False)
    closed: bool = False

    def close(self) -> None:
        """Disconnect (which also stops a local Ray we started) and restore the environment."""
        if self.closed:
            return
        self.closed = True
        if ray.is_initialized():
            ray.shutdown()
        for key, value in self._saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        if self._saved_env:
            _refresh_ray_config()
        if self.owns_temp_dir and self.temp_dir:
            shutil.rmtree(self.temp_dir, ignore_errors=True)


def _refresh_ray_config() -> None:
    """Make Ray's cached C++ config re-read RAY_AUTH_MODE (it caches it at first use)."""
    try:
        import ray._raylet

        raylet: Any = ray._raylet  # private and untyped: read through Any
        raylet.Config.initialize("")
        raylet.AuthenticationTokenLoader.instance().reset_cache()
    except Exception:  # noqa: BLE001 - private API; a stale cache only matters for a later local ray.init
        pass


def _private_temp_dir(temp_dir: str | None) -> tuple[str, bool]:
    if temp_dir is None:
        return tempfile.mkdtemp(prefix="catgait-ray-", dir="/tmp"), True
    path = os.path.abspath(temp_dir)
    if len(path) > MAX_TEMP_DIR_LEN:
        raise ValueError(
            f"Ray temp dir {path!r} is {len(path)} characters long; Ray's unix sockets need a path of at most "
            f"{MAX_TEMP_DIR_LEN} (e.g. one made by tempfile.mkdtemp(dir='/tmp'))"
        )
    os.makedirs(path, exist_ok=True)
    return path, False


def _write_token(temp_dir: str) -> str:
    from ray._private.authentication.authentication_token_generator import generate_new_authentication_token

    path = os.path.join(temp_dir, "auth_token")
    if not os.path.exists(path):
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as f:
            f.write(generate_new_authentication_token())
    return path


def connect_ray(
    address: str | None = None,
    num_cpus: int | None = None,
    temp_dir: str | None = None,
    *,
    object_store_memory: int | None = None,
    log_to_driver: bool = False,
    include_dashboard: bool = False,
    worker_niceness: int | None = None,
) -> RayConnection:
    """Start a private local Ray (address None) or join the cluster at `address` ("host:port" or "auto").

    A local Ray gets `num_cpus` CPUs (None: all of this machine's) and keeps all its files in
    `temp_dir` (None: a new short dir under /tmp, removed again by `close()`). Worker output is not
    forwarded to this process by default (PyBullet is chatty); it stays in the session logs.
    Ray runs its workers at nice 15 (so raylet, GCS and this process keep priority); on a machine
    shared with other CPU-bound work that starves the rollouts, and `worker_niceness=0` evens it out.
    """
    if ray.is_initialized():
        raise RuntimeError("Ray is already initialised in this process; use the existing connection")
    if num_cpus is not None and num_cpus < 1:
        raise ValueError(f"num_cpus must be at least 1, got {num_cpus}")
    if address is not None:
        if num_cpus is not None or worker_niceness is not None:
            raise ValueError("num_cpus and worker_niceness apply to a local Ray only; a cluster has its own")
        # the nodes' own environment may lack the floating-point profile: hand it to this job's workers
        ray.init(address=address, log_to_driver=log_to_driver, _temp_dir=temp_dir,
                 runtime_env={"env_vars": dict(PINNED_ENV)})
        return RayConnection(address=address, started_local=False, temp_dir=temp_dir)

    tmp, owned = _private_temp_dir(temp_dir)
    saved = {key: os.environ.get(key) for key in _ENV_KEYS}
    try:
        os.makedirs(os.path.join(tmp, "ray"), exist_ok=True)  # $RAY_TMPDIR/ray/ replaces /tmp/ray/
        os.environ["RAY_TMPDIR"] = tmp
        if os.environ.get("RAY_AUTH_MODE", "").lower() != "disabled":
            os.environ["RAY_AUTH_MODE"] = "token"
            if not (os.environ.get("RAY_AUTH_TOKEN") or os.environ.get("RAY_AUTH_TOKEN_PATH")):
                os.environ["RAY_AUTH_TOKEN_PATH"] = _write_token(tmp)
        _refresh_ray_config()
        context = ray.init(
            num_cpus=num_cpus,
            object_store_memory=object_store_memory,
            include_dashboard=include_dashboard,
            log_to_driver=log_to_driver,
            _temp_dir=tmp,
            _system_config={"worker_niceness": int(worker_niceness)} if worker_niceness is not None else None,
        )
    except BaseException:
        conn = RayConnection(address="", started_local=True, temp_dir=tmp, owns_temp_dir=owned, _saved_env=saved)
        conn.close()
        raise
    info: dict[str, Any] = context.address_info  # type: ignore[attr-defined]  # a local init: a RayContext
    gcs = info.get("gcs_address") or info.get("address", "")
    return RayConnection(address=gcs, started_local=True, temp_dir=tmp, owns_temp_dir=owned, _saved_env=saved)


def check_head_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Raise ConnectionError naming the address unless a TCP connection to the head's GCS port opens.

    `ray start --address` to a wrong address retries for a long time before it fails; this answers at once.
    """
    host, _, port = address.rpartition(":")
    if not host or not port.isdigit():
        raise ValueError(f"Ray head address must be HOST:PORT, got {address!r}")
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ConnectionError(f"cannot reach the Ray head at {address}: {exc.strerror or exc}") from None


def ray_start_command(address: str, num_cpus: int | None = None, temp_dir: str | None = None) -> list[str]:
    """The `ray start` command line of a worker node that joins `address` and blocks in the foreground."""
    local_ray = Path(sys.executable).with_name("ray")
    cmd = [str(local_ray) if local_ray.exists() else "ray", "start", "--address", address, "--block"]
    if num_cpus is not None:
        if num_cpus < 1:
            raise ValueError(f"num_cpus must be at least 1, got {num_cpus}")
        cmd += ["--num-cpus", str(int(num_cpus))]
    if temp_dir is not None:
        cmd += ["--temp-dir", temp_dir]
    return cmd


def start_worker_node(address: str, num_cpus: int | None = None, temp_dir: str | None = None) -> int:
    """Run a Ray worker node that joins the head at `address` until it is stopped; return its exit code.

    A thin wrapper over `ray start --block` (foreground, so a supervisor or a terminal owns it); its
    workers use this interpreter, so they import the catgait installed here. SIGTERM and SIGHUP are
    passed on to `ray start` as SIGTERM, which stops the node's raylet and workers; Ctrl-C reaches it
    directly (same process group), so SIGINT is not passed on twice. `ray start` exits with 1 after a
    SIGTERM by design; a stop we passed on is reported as 0.
    """
    proc = subprocess.Popen(ray_start_command(address, num_cpus, temp_dir))
    stopped: list[int] = []

    def forward(signum: int, _frame: object) -> None:
        stopped.append(signum)
        proc.send_signal(signal.SIGTERM)

    previous = {
        signal.SIGTERM: signal.signal(signal.SIGTERM, forward),
        signal.SIGHUP: signal.signal(signal.SIGHUP, forward),
        signal.SIGINT: signal.signal(signal.SIGINT, lambda _s, _f: None),
    }
    try:
        code = proc.wait()
        return 0 if stopped and code in (1, -signal.SIGTERM, 128 + signal.SIGTERM) else code
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
