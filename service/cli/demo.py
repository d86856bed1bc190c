"""The README's main job (`catgait demo`): the service on the embedded default (SQLite in the working
directory + local Ray), a short fixed-speed NSGA-II job seeded with the reference gait, followed with
the progress bar, then the dashboard's address; the server keeps running until Ctrl-C (or `--exit`).

The server runs as a `catgait serve` subprocess (its log goes to catgait-serve.log) so the progress bar
is not interleaved with server logs; a catgait server already answering on the port is reused, and so
is a demo job with the same spec (a second `make demo` shows the first one's results at once).
SIGTERM/SIGHUP stop the server child as Ctrl-C does (and it gets SIGTERM if the demo itself dies);
a server that dies under the demo is a non-zero exit that says so.
"""

from __future__ import annotations

import argparse
import ctypes
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from service.cli import CLIError

if TYPE_CHECKING:  # imported lazily: `catgait evaluate` registers this module's arguments too
    from service.cli.client_commands import ApiClient

DEMO_SPEC = {
    "name": "demo: fixed-speed, seeded with the reference walk",
    "problem": "fixed-speed",
    "pop_size": 12,
    "generations": 3,
    "seed": 1,
    "trial_seconds": 4.0,  # > 1 s warm-up + two strides: realised duty, phase offsets and stride measurable
    "seed_with_reference": True,
}
LOG_FILE = "catgait-serve.log"
PR_SET_PDEATHSIG = 1


class Terminated(Exception):
    """SIGTERM or SIGHUP arrived: unwind (stopping the server child) and exit 128 + signal."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextmanager
def _signals_unwind() -> Iterator[None]:
    """Turn SIGTERM/SIGHUP into Terminated while the demo runs, so `finally` blocks stop the child."""

    def handler(signum: int, _frame: FrameType | None) -> None:
        raise Terminated(signum)

    old = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def _die_with_parent() -> None:
    """In the server child (Linux): SIGTERM when the demo process dies, however it dies."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: Ctrl-C and SIGTERM still reach it through the demo
        pass


def _server_exit(proc: subprocess.Popen[bytes]) -> str:
    tail = Path(LOG_FILE).read_text(errors="replace").strip().splitlines()[-1:] if Path(LOG_FILE).exists() else []
    return f"`catgait serve` exited with code {proc.returncode} (log: {LOG_FILE}): {(tail or ['(no output)'])[0]}"


def _healthy(url: str) -> bool:
    import httpx

    try:
        return httpx.get(f"{url}/healthz", timeout=2.0).status_code == 200
    except httpx.HTTPError:
        return False


def _start_server(args: argparse.Namespace, url: str) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-m", "service.cli", "serve", "--port", str(args.port), "--evaluator", args.evaluator]
    if args.db:
        cmd += ["--db", args.db]
    if args.cpus:
        cmd += ["--cpus", str(args.cpus)]
    print(f"starting `catgait serve` on {url} (log: {LOG_FILE}) ...", flush=True)
    with Path(LOG_FILE).open("ab") as log:  # the child keeps its own copy of the descriptor
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent)
    print(f"server pid {proc.pid}", flush=True)
    deadline = time.monotonic() + args.startup_timeout
    while not _healthy(url):
        if proc.poll() is not None:
            raise CLIError(_server_exit(proc))
        if time.monotonic() > deadline:
            stop_server(proc)
            raise CLIError(f"`catgait serve` did not answer on {url} within {args.startup_timeout:.0f} s")
        time.sleep(0.3)
    return proc


def stop_server(proc: subprocess.Popen[bytes], *, timeout: float = 30.0) -> None:
    """SIGTERM a `catgait serve` (uvicorn shuts down gracefully, the runner requeues its job); SIGKILL
    it if it has not exited after `timeout` s. Also what the API latency benchmark stops its server with."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _print_front(client: ApiClient, job_id: int) -> None:
    front = client.get(f"/api/jobs/{job_id}/pareto")
    names = front["objective_names"]
    rows = sorted(
        (f[names.index("speed")], f[names.index("torque")], cv, o) for f, cv, o in
        zip(front["objectives"], front["cv"], front["origin"], strict=True)
    )
    print(f"first front of generation {front['generation']}: {front['size']} gait(s)")
    print("    speed m/s   torque  feasible  individual")
    for speed, torque, cv, o in rows:
        print(f"   {-speed:9.3f}  {torque:7.3f}  {'yes' if cv <= 0 else 'no':>8}  {o['generation']}/{o['index']}")


def _same_spec(job: dict[str, Any]) -> bool:
    spec = job.get("spec") or {}
    return job.get("name") == DEMO_SPEC["name"] and all(
        spec.get(k) == v for k, v in DEMO_SPEC.items() if k != "name"
    )


def _demo_job(client: ApiClient) -> dict[str, Any]:
    """The newest job with the demo's spec if it completed or is still on its way; else a new one."""
    from service.cli.client_commands import TERMINAL

    found = next((j for j in client.get("/api/jobs", limit=200)["items"] if _same_spec(j)), None)
    if found is not None and (found["status"] == "completed" or found["status"] not in TERMINAL):
        if found["status"] == "paused":
            found = client.post(f"/api/jobs/{found['id']}/resume")
        print(f"reusing job {found['id']} ({found['status']}): same spec as this demo; "
              "`catgait submit` runs a new one", flush=True)
        return found
    job = client.post("/api/jobs", DEMO_SPEC)
    why = f" (job {found['id']} with this spec is {found['status']})" if found is not None else ""
    print(f"submitted job {job['id']}{why}: fixed-speed, pop {DEMO_SPEC['pop_size']}, "
          f"{DEMO_SPEC['generations']} generations, {DEMO_SPEC['trial_seconds']:g} s PyBullet trials", flush=True)
    return job


def run_demo(args: argparse.Namespace) -> int:
    try:
        with _signals_unwind():
            return _run(args)
    except Terminated as exc:
        sys.stderr.write(f"catgait: demo stopped by {exc} (the server was stopped too)\n")
        return 128 + exc.signum


def _run(args: argparse.Namespace) -> int:
    from service.cli.client_commands import ApiClient, follow_job

    url = f"http://127.0.0.1:{args.port}"
    proc = None
    if _healthy(url):
        print(f"using the catgait server already running at {url}")
    else:
        proc = _start_server(args, url)
    try:
        with ApiClient(url) as client:
            try:
                job = _demo_job(client)
                final = follow_job(client, job["id"], interval=0.5)
            except CLIError:
                if proc is not None and proc.poll() is not None:
                    raise CLIError(_server_exit(proc)) from None
                raise
            if final["status"] != "completed":
                raise CLIError(f"demo job {final['id']} {final['status']}: {(final.get('error') or '').strip()[:200]}")
            _print_front(client, job["id"])
        print(f"dashboard: {url}/   (this job: {url}/jobs/{job['id']}; API docs: {url}/docs)")
        print(f"export:    catgait export {job['id']} --format csv --server {url}")
        print(f"report:    catgait report {job['id']} --out report/ --server {url}")
        if args.exit or proc is None:
            return 0
        print("the server keeps running; press Ctrl-C to stop it", flush=True)
        try:
            proc.wait()
        except KeyboardInterrupt:
            print("\nstopping the server ...", flush=True)
            return 0
        raise CLIError(_server_exit(proc))  # it died under us: not a clean end of the demo
    finally:
        if proc is not None:
            stop_server(proc)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=8000, help="port of the local server (default 8000)")
    p.add_argument("--db", help="database URL (default: sqlite:///catgait.sqlite in the working directory)")
    p.add_argument("--evaluator", choices=("ray", "pool", "serial"), default="ray")
    p.add_argument("--cpus", type=int, help="CPUs for the local Ray (default: all)")
    p.add_argument("--exit", action="store_true", help="stop the server once the job is done")
    p.add_argument("--startup-timeout", type=float, default=120.0, help=argparse.SUPPRESS)
