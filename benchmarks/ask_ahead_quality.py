"""Does one step of lag in selection (`ask_ahead: 1`) cost convergence? Real fixed-speed jobs (PyBullet
rollouts, serial evaluator, the real runner on a scratch SQLite database), the same seed and spec
with and without the option; prints the hypervolume of every committed step's survivors (the API's
reference point for fixed-speed) and the best of each objective, and the two runs side by side.

    .venv/bin/python benchmarks/ask_ahead_quality.py --pop 20 --batch 10 --generations 16 --seconds 1.5 --seeds 1 2

`--generations` counts generations' worth of evaluations, as in `cluster_scale.py`: the steady-state
job has 1 + (generations - 1) * pop / batch steps. A small population and short trials keep it to
minutes on one core; what it shows is whether the lagged ask ruins the search, not thesis figures.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import select

from service.jobs.convergence import hypervolume, static_reference
from service.jobs.spec import validate_job
from service.runner.runner import JobRunner
from service.storage import reads
from service.storage import repository as repo
from service.storage.engine import get_engine, session_factory
from service.storage.migrate import upgrade
from service.storage.models import GenerationRow, population_arrays
from workers.local import SerialEvaluator


def run_job(url: str, spec_data: dict[str, Any]) -> tuple[list[tuple[int, int, float, float, float]], float]:
    """Run one job to completion; per committed step (step, evaluations, HV, best torque, best speed
    objective among feasible survivors) and the wall seconds."""
    sessions = session_factory(get_engine(url))
    job = validate_job(spec_data)
    with sessions() as s:
        job_id = repo.create_job(s, job=job).id
    t = time.perf_counter()
    (res,) = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=60,
                       heartbeat_seconds=5).run_forever(job_id=job_id, once=True)
    wall = time.perf_counter() - t
    if res.outcome != "completed":
        raise RuntimeError(f"job {job_id} ended {res.outcome}: {res.error}")
    ref = static_reference(job.spec.problem, job.description)
    assert ref is not None
    out = []
    with sessions() as s:
        rows = s.scalars(select(GenerationRow).where(GenerationRow.job_id == job_id, GenerationRow.state == "committed")
                         .order_by(GenerationRow.gen)).all()
        for r in rows:
            pop = population_arrays(r)
            F, CV = pop["F"], pop["CV"].reshape(-1)
            ok = F[CV <= 0.0]
            best = ok.min(axis=0) if len(ok) else np.full(F.shape[1], np.nan)
            out.append((r.gen, int(r.n_eval or 0), hypervolume(F, CV, ref), float(best[0]), float(best[1])))
        assert reads.get_job(s, job_id=job_id).status == "completed"
    return out, wall


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=20)
    ap.add_argument("--batch", type=int, default=10)
    ap.add_argument("--generations", type=int, default=16)
    ap.add_argument("--seconds", type=float, default=1.5, help="trial length of each rollout")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    args = ap.parse_args(argv)
    if not 1 <= args.batch <= args.pop:
        print("ask_ahead_quality: --batch must be between 1 and --pop", file=sys.stderr)
        return 2
    steps = 1 + -(-(args.generations - 1) * args.pop // args.batch)
    for seed in args.seeds:
        runs = {}
        with tempfile.TemporaryDirectory(prefix="aaq_") as tmp:
            for ahead in (0, 1):
                url = f"sqlite:///{Path(tmp) / f'q{ahead}.sqlite'}"
                upgrade(url)
                spec = {"problem": "fixed-speed", "pop_size": args.pop, "generations": steps, "seed": seed,
                        "steady_batch": args.batch, "trial_seconds": args.seconds, "seed_with_reference": True,
                        "seed_spread": 0.05, **({"ask_ahead": 1} if ahead else {})}
                runs[ahead] = run_job(url, spec)
        (a, wa), (b, wb) = runs[0], runs[1]
        print(f"seed {seed}: pop {args.pop}, batch {args.batch}, {steps} steps, trial {args.seconds} s; "
              f"wall {wa:.0f} s / {wb:.0f} s")
        print("step evals | ask_ahead=0: HV  best_torque best_speed_obj | ask_ahead=1: HV  best_torque best_speed_obj")
        for (g, n, hv, t, v), (_, _, hv1, t1, v1) in zip(a, b, strict=True):
            print(f"{g:4d} {n:5d} | {hv:.4f} {t:9.3f} {v:8.4f} | {hv1:.4f} {t1:9.3f} {v1:8.4f}")
        print(f"final HV: ask_ahead=0 {a[-1][2]:.4f}, ask_ahead=1 {b[-1][2]:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
