"""`catgait submit | status | pause | resume | cancel | export | problems`: the CLI client of the REST API.

It talks HTTP only (httpx), so it works against a server on another machine as well as against the
local `catgait serve`: `--server URL` (default $CATGAIT_SERVER or http://127.0.0.1:8000) and the token
from $CATGAIT_API_TOKEN. Every failure is one line on stderr and a non-zero exit: 2 for a refused
request or an unreachable server (CLIError), 1 for a followed job that failed or was cancelled.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Any

import httpx

from service.cli import CLIError

DEFAULT_SERVER = "http://127.0.0.1:8000"
TERMINAL = ("completed", "failed", "cancelled")


class ApiClient:
    """A thin httpx wrapper that turns every failure into a one-line CLIError."""

    def __init__(self, server: str, token: str | None = None, timeout: float = 30.0) -> None:
        self.server = server.rstrip("/")
        headers = {"Accept": "application/json"}
        if token:
            headers["Authorization"] = f"Bearer {token}"
        self._http = httpx.Client(base_url=self.server, headers=headers, timeout=timeout)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> ApiClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check(self, resp: httpx.Response) -> httpx.Response:
        if resp.status_code < 400:
            return resp
        try:
            detail = resp.json().get("detail")
        except (ValueError, AttributeError):
            detail = None
        detail = detail if isinstance(detail, str) else (resp.text.strip().splitlines() or [resp.reason_phrase])[0]
        hint = " (set CATGAIT_API_TOKEN)" if resp.status_code == 401 else ""
        raise CLIError(f"{detail}{hint} [HTTP {resp.status_code}]")

    def request(self, method: str, path: str, **kwargs: Any) -> httpx.Response:
        try:
            return self._check(self._http.request(method, path, **kwargs))
        except httpx.ConnectError:
            raise CLIError(f"cannot reach the catgait server at {self.server} (is `catgait serve` running?)") from None
        except httpx.TimeoutException:
            raise CLIError(f"the catgait server at {self.server} did not answer in time") from None
        except httpx.HTTPError as exc:
            raise CLIError(f"request to {self.server}{path} failed: {type(exc).__name__}: {exc}") from None

    def get(self, path: str, **params: Any) -> Any:
        return self.request("GET", path, params={k: v for k, v in params.items() if v is not None}).json()

    def post(self, path: str, body: Any = None) -> Any:
        return self.request("POST", path, json=body).json()

    def download(self, path: str, out: Path, **params: Any) -> int:
        """Stream a response body to `out` (written to a temporary name first, then renamed)."""
        tmp = out.with_name(out.name + ".part")
        try:
            with self._http.stream("GET", path, params=params) as resp:
                if resp.status_code >= 400:
                    resp.read()
                    self._check(resp)
                size = 0
                with tmp.open("wb") as f:
                    for chunk in resp.iter_bytes():
                        f.write(chunk)
                        size += len(chunk)
        except httpx.ConnectError:
            raise CLIError(f"cannot reach the catgait server at {self.server} (is `catgait serve` running?)") from None
        except httpx.HTTPError as exc:
            tmp.unlink(missing_ok=True)
            raise CLIError(f"download from {self.server}{path} failed: {type(exc).__name__}: {exc}") from None
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise CLIError(f"cannot write {out}: {exc.strerror or exc}") from None
        tmp.replace(out)
        return size


def client_from_args(args: argparse.Namespace) -> ApiClient:
    return ApiClient(args.server, os.environ.get("CATGAIT_API_TOKEN") or None)


# ------------------------------------------------------------------------------------------ follow


def _fmt_s(seconds: float | None) -> str:
    if seconds is None or not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else (
        f"{seconds // 60}:{seconds % 60:02d}")


def follow_job(client: ApiClient, job_id: int, interval: float = 1.0, out: Any = None) -> dict[str, Any]:
    """A live tqdm bar (generations; evaluations/s, ETA and hypervolume from the server) until the job
    is completed, failed or cancelled; returns the final job."""
    from tqdm import tqdm

    job = client.get(f"/api/jobs/{job_id}")
    bar = tqdm(total=job["generations_total"], unit="gen", desc=f"job {job_id}", file=out or sys.stderr,
               dynamic_ncols=True, mininterval=0.5, bar_format="{desc}: {percentage:3.0f}%|{bar}| {n}/{total} "
               "gen [{elapsed}{postfix}]")
    try:
        while True:
            bar.n = job["generation"]
            rate = job["evaluations_per_s"]
            hv = job["hypervolume"]
            pending = f"{job['pending_done']}/{job['pending_total']}" if job["pending_generation"] else "-"
            bar.set_postfix_str(
                f"{job['status']}, evals {job['evaluations_done']} (+{pending}), "
                f"{'?' if rate is None else f'{rate:.1f}'} eval/s, ETA {_fmt_s(job['eta_s'])}, "
                f"HV {'?' if hv is None else f'{hv:.4f}'}",
                refresh=True,
            )
            if job["status"] in TERMINAL:
                return job
            time.sleep(interval)
            job = client.get(f"/api/jobs/{job_id}")
    finally:
        bar.close()


def _finish(job: dict[str, Any]) -> int:
    if job["status"] == "completed":
        hv = job["hypervolume"]
        print(f"job {job['id']} completed: {job['generation']} generations, {job['evaluations_done']} evaluations"
              + ("" if hv is None else f", hypervolume {hv:.4f}"))
        return 0
    why = (job.get("error") or "").strip().splitlines()
    sys.stderr.write(f"catgait: job {job['id']} {job['status']}" + (f": {why[0]}" if why else "") + "\n")
    return 1


# ---------------------------------------------------------------------------------------- commands


def _config_items(items: list[str]) -> dict[str, Any]:
    config: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise CLIError(f"--config takes KEY=VALUE (VALUE in JSON), got {item!r}")
        try:
            config[key] = json.loads(raw)
        except json.JSONDecodeError:
            config[key] = raw
    return config


def cmd_submit(args: argparse.Namespace) -> int:
    spec: dict[str, Any] = {"problem": args.problem}
    for key, value in (("pop_size", args.pop), ("generations", args.generations), ("seed", args.seed),
                       ("trial_seconds", args.seconds), ("name", args.name), ("keep_every_k", args.keep_every),
                       ("crossover_prob", args.crossover_prob), ("mutation_prob", args.mutation_prob),
                       ("seed_spread", args.seed_spread), ("steady_batch", args.steady_batch),
                       ("ask_ahead", args.ask_ahead), ("steady_inflight", args.steady_inflight)):
        if value is not None:
            spec[key] = value
    if args.seed_reference:
        spec["seed_with_reference"] = True
    if args.config:
        spec["problem_config"] = _config_items(args.config)
    with client_from_args(args) as client:
        job = client.post("/api/jobs", spec)
        print(job["id"], flush=True)
        if not args.follow:
            return 0
        try:
            return _finish(follow_job(client, job["id"], interval=args.interval))
        except KeyboardInterrupt:
            sys.stderr.write(f"catgait: stopped following job {job['id']}; it keeps running "
                             f"(`catgait status {job['id']}`)\n")
            return 130


def _status_line(j: dict[str, Any]) -> str:
    rate = j["evaluations_per_s"]
    hv = j["hypervolume"]
    return (f"{j['id']:>5}  {j['status']:<9}  {j['problem']:<11}  {j['generation']:>6}/{j['generations_total']:<6}  "
            f"{j['evaluations_done']:>8}  {'-' if rate is None else f'{rate:.1f}':>7}  {_fmt_s(j['eta_s']):>8}  "
            f"{'-' if hv is None else f'{hv:.4f}':>7}  {j['name'] or ''}")


def cmd_status(args: argparse.Namespace) -> int:
    with client_from_args(args) as client:
        if args.job is None:
            page = client.get("/api/jobs", limit=args.limit)
            if args.json:
                print(json.dumps(page))
                return 0
            print(f"{'id':>5}  {'status':<9}  {'problem':<11}  {'generation':>13}  {'evals':>8}  {'eval/s':>7}  "
                  f"{'ETA':>8}  {'HV':>7}  name")
            for j in page["items"]:
                print(_status_line(j))
            if page["total"] > len(page["items"]):
                print(f"({len(page['items'])} of {page['total']} jobs, newest first)")
            return 0
        job = client.get(f"/api/jobs/{args.job}")
        if args.json:
            print(json.dumps(job))
            return 0
        for key in ("id", "name", "problem", "status", "generation", "generations_total", "evaluations_done",
                    "evaluations_per_s", "eta_s", "hypervolume", "pending_generation", "lease_owner", "error"):
            value = job[key]
            if key == "eta_s":
                value = _fmt_s(value)
            print(f"{key:<18} {value if value is not None else '-'}")
        return 0


def cmd_transition(args: argparse.Namespace) -> int:
    with client_from_args(args) as client:
        job = client.post(f"/api/jobs/{args.job}/{args.command}")
    print(f"job {job['id']}: {job['status']}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    out = Path(args.out or f"catgait-job-{args.job}.{args.format}")
    with client_from_args(args) as client:
        size = client.download(f"/api/jobs/{args.job}/export", out, format=args.format)
    print(f"wrote {out} ({size} bytes)")
    return 0


def _bounds(o: dict[str, Any]) -> str:
    lo, hi = o.get("minimum"), o.get("maximum")
    if lo is None and hi is None:
        return "-"
    return f"[{'' if lo is None else f'{lo:g}'}, {'' if hi is None else f'{hi:g}'}]"


def _default(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 40 else text[:37] + "..."


def cmd_problems(args: argparse.Namespace) -> int:
    """The server's problem catalogue: one line per problem, or one problem's options in full."""
    with client_from_args(args) as client:
        catalogue = client.get("/api/problems")
    problems = catalogue
    if args.name is not None:
        problems = [p for p in catalogue if p["name"] == args.name]
        if not problems:
            raise CLIError(f"unknown problem {args.name!r}; known: {', '.join(p['name'] for p in catalogue)}")
    if args.json:
        print(json.dumps(problems if args.name is None else problems[0]))
        return 0
    for p in problems:
        objs = ", ".join(f"{o['name']} ({o['stored_title'].split('(', 1)[1]}" for o in p["objectives"])
        print(f"{p['name']}: {p['n_var']} variables{', rollout (trial_seconds)' if p['rollout'] else ''}; "
              f"objectives {objs}")
        if args.name is None:
            print(f"    --config keys: {', '.join(o['name'] for o in p['options'])}")
            continue
        cons = "; ".join(f"{c['name']}: {c['meaning']}" for c in p["constraints"])
        print(f"  constraints (feasible when <= 0): {cons}" if cons else "  constraints: none")
        print(f"  {'option':<24} {'type':<14} {'default':<42} {'bounds':<12} {'unit':<6} meaning")
        for o in p["options"]:
            via = f" (job field {o['job_field']})" if o.get("job_field") else ""
            print(f"  {o['name']:<24} {o['type']:<14} {_default(o['default']):<42} {_bounds(o):<12} "
                  f"{o['unit'] or '-':<6} {o['meaning']}{via}")
        print(f"  hypervolume: {p['hypervolume_rule']}")
    if args.name is None:
        print("(`catgait problems NAME` for types, defaults, bounds, units and meanings)")
    return 0


def _job_id(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"job id must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"job id must be a positive integer, got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--server", default=os.environ.get("CATGAIT_SERVER", DEFAULT_SERVER),
                       help=f"API base URL (default $CATGAIT_SERVER or {DEFAULT_SERVER}); "
                       "token from $CATGAIT_API_TOKEN")

    p = subparsers.add_parser("submit", help="submit an optimisation job; prints its id (--follow: live progress)")
    p.add_argument("--problem", required=True, help="fixed-speed, cpg-gru, zdt1, zdt2 or zdt3")
    p.add_argument("--pop", type=int, help="population size (default 100; cpg-gru 1000)")
    p.add_argument("--generations", type=int, help="generations incl. the initial one (default 2000)")
    p.add_argument("--seed", type=int, help="RNG seed (default: random, stored with the job)")
    p.add_argument("--seconds", type=float, help="trial length of a rollout problem (s)")
    p.add_argument("--seed-reference", action="store_true", help="put the problem's reference genome(s) in gen 1")
    p.add_argument("--keep-every", type=int, help="keep the genomes of every K-th generation (retention)")
    p.add_argument("--crossover-prob", type=float, help="SBX probability per mating (default 0.3, the thesis's)")
    p.add_argument("--mutation-prob", type=float, help="PM probability per offspring (default 0.1, the thesis's)")
    p.add_argument("--seed-spread", type=float,
                   help="with --seed-reference: fill gen 1 with noisy copies of the seeds (fraction of each range)")
    p.add_argument("--steady-batch", type=int, metavar="B",
                   help="steady-state NSGA-II: apply results in batches of B as they arrive (default: generational)")
    p.add_argument("--ask-ahead", type=int, metavar="0|1",
                   help="with --steady-batch: 1 breeds each step's offspring one step early and dispatches them "
                        "while the previous step is evaluated (docs/scale.md)")
    p.add_argument("--steady-inflight", type=int, metavar="N",
                   help="with --steady-batch: keep N evaluations in flight (default: the population size); "
                        "more than the population keeps a cluster with more workers busy (docs/scale.md)")
    p.add_argument("--config", action="append", default=[], metavar="KEY=VALUE",
                   help="problem config entry (`catgait problems NAME` lists the keys)")
    p.add_argument("--name", help="display name")
    p.add_argument("--follow", action="store_true", help="show a live progress bar until the job ends")
    p.add_argument("--interval", type=float, default=1.0, help="seconds between progress polls")
    common(p)
    p.set_defaults(func=cmd_submit)

    s = subparsers.add_parser("status", help="list jobs, or show one job's progress")
    s.add_argument("job", nargs="?", type=_job_id, help="job id (default: list the newest jobs)")
    s.add_argument("--limit", type=int, default=20, help="jobs to list")
    s.add_argument("--json", action="store_true", help="print the API's JSON")
    common(s)
    s.set_defaults(func=cmd_status)

    for action, text in (("pause", "pause a job (resumes exactly where it stopped)"),
                         ("resume", "resume a paused or failed job"), ("cancel", "cancel a job for good")):
        t = subparsers.add_parser(action, help=text)
        t.add_argument("job", type=_job_id)
        common(t)
        t.set_defaults(func=cmd_transition)

    q = subparsers.add_parser("problems", help="the problems a job can use and their --config options")
    q.add_argument("name", nargs="?", help="one problem: its options with type, default, bounds, unit, meaning")
    q.add_argument("--json", action="store_true", help="print the API's JSON")
    common(q)
    q.set_defaults(func=cmd_problems)

    e = subparsers.add_parser("export", help="download everything committed for a job (CSV, JSON or NPZ)")
    e.add_argument("job", type=_job_id)
    e.add_argument("--format", choices=("csv", "json", "npz"), default="json")
    e.add_argument("--out", help="output file (default catgait-job-ID.FORMAT)")
    common(e)
    e.set_defaults(func=cmd_export)
