"""`catgait climb NAME`: a speed climb through the REST API (chained, speed-pinned fixed-speed jobs).

Every stage is an ordinary job on the server, named `NAME/k`. The climb itself keeps no state: run
the same command again after a crash (of the client or the server) and it finds the stages that
exist by name, follows the one that is running, and submits only what is missing; since a stage's
spec is a pure function of the stages before it, the same command asks for the same jobs.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from service.cli import CLIError
from service.cli.client_commands import DEFAULT_SERVER, ApiClient, _config_items, client_from_args, follow_job


def _same_spec(stored: dict[str, Any], wanted: dict[str, Any]) -> bool:
    """Whether a stored job is the one asked for (the server fills in defaults the request left out)."""
    return all(stored.get(k) == v for k, v in wanted.items() if k != "name")


class RestStages:
    """The climb's `StageRunner` over HTTP: find the stage's job by name or submit it, follow it to its
    end, and read its final population back."""

    def __init__(self, client: ApiClient, interval: float = 2.0) -> None:
        self.client = client
        self.interval = interval
        self.job_ids: dict[str, int] = {}

    def _find(self, name: str) -> dict[str, Any] | None:
        page = self.client.get("/api/jobs", q=name, limit=200)
        same = [j for j in page["items"] if j["name"] == name]
        if len(same) > 1:
            raise CLIError(f"{len(same)} jobs are named {name!r}; a climb needs its stage names unique")
        return same[0] if same else None

    def run_stage(self, *, name: str, spec: dict[str, Any]) -> Any:
        from catgait_core.climb import StageOutcome

        job = self._find(name)
        if job is None:
            job = self.client.post("/api/jobs", {**spec, "name": name})
        elif not _same_spec(job["spec"], spec):
            raise CLIError(f"job {job['id']} is named {name!r} but has another spec: this climb was started "
                           "with other options (use another NAME, or the options it was started with)")
        self.job_ids[name] = job["id"]
        if job["status"] == "paused":
            raise CLIError(f"stage {name!r} (job {job['id']}) is paused: "
                           f"`catgait resume {job['id']}`, then climb again")
        if job["status"] not in ("completed", "failed", "cancelled"):
            job = follow_job(self.client, job["id"], interval=self.interval)
        if job["status"] != "completed":
            raise CLIError(f"stage {name!r} (job {job['id']}) is {job['status']}"
                           + (f": {job['error'].strip().splitlines()[0]}" if job.get("error") else ""))
        pop = self.client.get(f"/api/jobs/{job['id']}/generations/{job['generation']}")
        if pop["genomes"] is None:
            raise CLIError(f"stage {name!r} (job {job['id']}): its last generation has no genomes")
        return StageOutcome.from_population(np.array(pop["genomes"]), np.array(pop["objectives"]),
                                            np.array(pop["constraints"]), pop["constraint_names"])


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("climb", help="a speed climb: chained fixed-speed jobs pinned to faster and faster windows",
                       description="Runs an open fixed-speed search, then searches pinned to speed windows, each "
                       "seeded with the reference walk's speed ladder and the fastest gaits that walked before it. "
                       "Stage jobs are named NAME/0, NAME/1, ...; run the same command again to resume.")
    p.add_argument("name", help="the climb's name (its stage jobs are NAME/0, NAME/1, ...)")
    from catgait_core.climb import DEFAULT_STAGES

    p.add_argument("--stages", default=DEFAULT_STAGES,
                   help="comma-separated WINDOW:POPxGENS[*REPEAT]; WINDOW is lo-hi (m/s; a side may be empty), open "
                   "or auto (just above the fastest feasible gait so far); default %(default)s")
    p.add_argument("--seconds", type=float, default=5.0, help="trial length (s), default %(default)s")
    p.add_argument("--seed", type=int, default=1, help="RNG seed of stage 0 (stage k: seed + k)")
    p.add_argument("--seed-spread", type=float, default=0.02, help="noise of gen 1's copies of the seeds")
    p.add_argument("--crossover-prob", type=float, default=0.9, help="SBX probability (default %(default)s)")
    p.add_argument("--mutation-prob", type=float, default=1.0, help="PM probability (default %(default)s)")
    p.add_argument("--keep-every", type=int, default=1, help="keep the genomes of every K-th generation")
    p.add_argument("--carriers", type=int, help="genomes carried into each stage (default: a third of its pop)")
    p.add_argument("--push", type=float, default=0.2, help="speed push of the pinned stages (0: off)")
    p.add_argument("--config", action="append", default=[], metavar="KEY=VALUE",
                   help="fixed-speed problem config for every stage (e.g. sim=...)")
    p.add_argument("--out", type=Path, help="write the stages and the union front here (JSON)")
    p.add_argument("--interval", type=float, default=2.0, help="seconds between progress polls")
    p.add_argument("--server", default=os.environ.get("CATGAIT_SERVER", DEFAULT_SERVER),
                   help="API base URL (default $CATGAIT_SERVER); token from $CATGAIT_API_TOKEN")
    p.set_defaults(func=cmd_climb)


def cmd_climb(args: argparse.Namespace) -> int:
    from catgait_core.climb import parse_stages, union_front
    from service.jobs.climb import StageRecord, run_climb
    from service.jobs.spec import SpecError

    try:
        stages = parse_stages(args.stages)
    except ValueError as exc:
        raise CLIError(f"--stages: {exc}") from None
    config = _config_items(args.config)
    for key in ("seeds", "speed_min", "speed_max", "speed_push"):
        if key in config:
            raise CLIError(f"--config {key}: set by the climb for each stage")
    base = {"trial_seconds": args.seconds, "seed": args.seed, "seed_spread": args.seed_spread,
            "crossover_prob": args.crossover_prob, "mutation_prob": args.mutation_prob,
            "keep_every_k": args.keep_every, "problem_config": config}
    total = sum(s.rollouts for s in stages)
    print(f"climb {args.name}: {len(stages)} stages, {total} rollouts of {args.seconds:g} s", flush=True)

    def report(r: StageRecord) -> None:
        lo, hi = ("-" if v is None else f"{v:g}" for v in r.window)
        print(f"stage {r.name} (job {runner.job_ids[r.name]}): window {lo}..{hi} m/s, "
              f"{int(r.outcome.feasible.sum())} feasible, fastest feasible {r.fastest_feasible:.3f} m/s, "
              f"fastest that walked {float(r.outcome.speed[r.outcome.walked].max(initial=0.0)):.3f} m/s", flush=True)

    with client_from_args(args) as client:
        runner = RestStages(client, interval=args.interval)
        try:
            records = run_climb(stages=stages, runner=runner, base=base, name=args.name,
                                carriers=args.carriers, push=args.push, progress=report)
        except SpecError as exc:
            raise CLIError(str(exc)) from None
    X, F = union_front([r.outcome for r in records])
    if len(F):
        print(f"front: {len(F)} feasible non-dominated gaits, {-F[0, 1]:.3f} to {-F[-1, 1]:.3f} m/s")
    else:
        print("front: no feasible gait")
    if args.out:
        doc = {"name": args.name, "stages": [{"name": r.name, "job": runner.job_ids[r.name], "window": list(r.window),
                                              "fastest_feasible": r.fastest_feasible} for r in records],
               "front": [{"speed": float(-f[1]), "torque": float(f[0]), "x": [float(v) for v in x]}
                         for x, f in zip(X, F, strict=True)]}
        args.out.write_text(json.dumps(doc, indent=1))
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
