"""The README's main job (`catgait demo`): the service on the embedded default (SQLite in the working
directory + local Ray), a short fixed-speed NSGA-II job seeded with the reference gait, followed with
the progress bar, then the dashboard's address; the server keeps running until Ctrl-C (or `--exit`).

The server runs as a `catgait serve` subprocess (its log goes to catgait-serve.log) so the progress bar
is not interleaved with server logs; a catgait server already answering on the port is reused.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from service.cli import CLIError

if TYPE_CHECKING:  # imported lazily: `catgait evaluate` registers this module's arguments too
    from service.cli.client_commands import ApiClient

DEMO_SPEC = {
    "name": "demo: fixed-speed, seeded with the reference walk",
    "problem": "fixed-speed",
    "pop_size": 12,
    "generations": 3,
    "seed": 1,
    "trial_seconds": 2.0,
    "seed_with_reference": True,
}
LOG_FILE = "catgait-serve.log"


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
    log = Path(LOG_FILE).open("ab")
    print(f"starting `catgait serve` on {url} (log: {LOG_FILE}) ...", flush=True)
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    log.close()
    deadline = time.monotonic() + args.startup_timeout
    while not _healthy(url):
        if proc.poll() is not None:
            tail = Path(LOG_FILE).read_text(errors="replace").strip().splitlines()[-1:] or ["(no output)"]
            raise CLIError(f"`catgait serve` exited with code {proc.returncode}: {tail[0]}")
        if time.monotonic() > deadline:
            _stop(proc)
            raise CLIError(f"`catgait serve` did not answer on {url} within {args.startup_timeout:.0f} s")
        time.sleep(0.3)
    return proc


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is None:
        proc.terminate()  # SIGTERM: uvicorn shuts down gracefully, the runner requeues its job
        try:
            proc.wait(timeout=30)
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


def run_demo(args: argparse.Namespace) -> int:
    from service.cli.client_commands import ApiClient, follow_job

    url = f"http://127.0.0.1:{args.port}"
    proc = None
    if _healthy(url):
        print(f"using the catgait server already running at {url}")
    else:
        proc = _start_server(args, url)
    try:
        with ApiClient(url) as client:
            job = client.post("/api/jobs", DEMO_SPEC)
            print(f"submitted job {job['id']}: fixed-speed, pop {DEMO_SPEC['pop_size']}, "
                  f"{DEMO_SPEC['generations']} generations, {DEMO_SPEC['trial_seconds']:g} s PyBullet trials")
            final = follow_job(client, job["id"], interval=0.5)
            if final["status"] != "completed":
                raise CLIError(f"demo job {final['id']} {final['status']}: {(final.get('error') or '').strip()[:200]}")
            _print_front(client, job["id"])
        print(f"dashboard: {url}/   (this job: {url}/jobs/{job['id']}; API docs: {url}/docs)")
        print(f"export:    catgait export {job['id']} --format csv --server {url}")
        if args.exit or proc is None:
            return 0
        print("the server keeps running; press Ctrl-C to stop it", flush=True)
        try:
            proc.wait()
        except KeyboardInterrupt:
            print("\nstopping the server ...", flush=True)
        return 0
    finally:
        if proc is not None:
            _stop(proc)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", type=int, default=8000, help="port of the local server (default 8000)")
    p.add_argument("--db", help="database URL (default: sqlite:///catgait.sqlite in the working directory)")
    p.add_argument("--evaluator", choices=("ray", "pool", "serial"), default="ray")
    p.add_argument("--cpus", type=int, help="CPUs for the local Ray (default: all)")
    p.add_argument("--exit", action="store_true", help="stop the server once the job is done")
    p.add_argument("--startup-timeout", type=float, default=120.0, help=argparse.SUPPRESS)
