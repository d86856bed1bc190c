"""The machines of the failover test as OS process sessions: a fleet of started processes (each in
its session, so a "machine" is killed as a whole), free ports, waits that show every log on timeout."""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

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


def base_env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RAY_", "CATGAIT_"))}
    env.update(PYTHONUNBUFFERED="1", RAY_USAGE_STATS_ENABLED="0")
    return env


def ray_temp_dir(fleet: Fleet, prefix: str) -> str:
    path = tempfile.mkdtemp(prefix=prefix, dir="/tmp")  # short: Ray's unix sockets live under it
    fleet.temp_dirs.append(path)
    os.makedirs(os.path.join(path, "ray"))  # $RAY_TMPDIR/ray replaces /tmp/ray
    return path
