"""Runner overhead: time per generation spent outside evaluation (ask, tell, DB writes) as a
fraction of evaluation time, for pop 100 on zdt1 and on fixed-speed, on SQLite and PostgreSQL.

    .venv/bin/python benchmarks/runner_overhead.py [--pop 100] [--zdt-generations 10]
        [--fixed-generations 3] [--trial-seconds 5.0] [--backends sqlite,postgresql]

The goal is < 2 % for fixed-speed and <= 1 ms of coordination per evaluation. The runner records
wall and evaluation seconds in every committed generation row; this script reads them back, and also
times pymoo's ask+tell alone (no database) to split the overhead into algorithm and storage.
Shorter trials than the thesis's make the fixed-speed ratio *harder* to meet, not easier.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path

import numpy as np
from sqlalchemy import select

from catgait_core.problems.registry import make_problem
from service.jobs.spec import validate_job
from service.runner.algorithm import Nsga2Driver
from service.runner.runner import JobRunner
from service.storage import repository as repo
from service.storage.engine import dispose_engines, get_engine, session_factory
from service.storage.migrate import upgrade
from service.storage.models import GenerationRow
from service.storage.scratch import scratch_postgres
from workers.local import SerialEvaluator


@contextmanager
def sqlite_db() -> Iterator[str]:
    with tempfile.TemporaryDirectory() as d:
        url = f"sqlite:///{Path(d) / 'bench.sqlite'}"
        upgrade(url)
        yield url
        dispose_engines()


def postgres_db() -> AbstractContextManager[str]:
    return scratch_postgres("catgait_bench")


def pymoo_only_overhead(spec_data: dict, generations: int) -> float:
    """Median seconds per generation of ask + tell with no storage (F from a cheap stand-in)."""
    spec = validate_job(spec_data).spec
    problem = make_problem(spec.problem, **spec.problem_kwargs())
    d = Nsga2Driver(spec, problem)
    rng = np.random.default_rng(0)
    times = []
    for _ in range(generations):
        t = time.perf_counter()
        X = d.ask()
        t_ask = time.perf_counter() - t
        F = rng.random((len(X), problem.n_obj))
        G = -rng.random((len(X), problem.n_constr))
        t = time.perf_counter()
        d.tell(F, G)
        times.append(t_ask + time.perf_counter() - t)
    return statistics.median(times)


def run(url: str, spec_data: dict) -> list[tuple[float, float, float]]:
    sessions = session_factory(get_engine(url))
    with sessions() as s:
        job_id = repo.create_job(s, job=validate_job(spec_data)).id
    runner = JobRunner(sessions=sessions, evaluator=SerialEvaluator(), lease_seconds=60, heartbeat_seconds=5)
    res = runner.run_forever(job_id=job_id, once=True)
    if res[0].outcome != "completed":
        raise RuntimeError(f"benchmark job ended {res[0].outcome}: {res[0].error}")
    with sessions() as s:
        rows = s.execute(
            select(GenerationRow.wall_s, GenerationRow.eval_s, GenerationRow.n_offspring)
            .where(GenerationRow.job_id == job_id)
            .order_by(GenerationRow.gen)
        ).all()
    return [(r.wall_s, r.eval_s, r.n_offspring) for r in rows]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pop", type=int, default=100)
    ap.add_argument("--zdt-generations", type=int, default=10)
    ap.add_argument("--fixed-generations", type=int, default=3)
    ap.add_argument("--trial-seconds", type=float, default=5.0, help="fixed-speed rollout length (thesis: 5 s)")
    ap.add_argument("--backends", default="sqlite,postgresql")
    args = ap.parse_args(argv)

    cases = [("zdt1", {"problem": "zdt1", "problem_config": {"n_var": 30}}, args.zdt_generations)]
    try:
        make_problem("fixed-speed", seconds=args.trial_seconds)
        cases.append(
            ("fixed-speed", {"problem": "fixed-speed", "trial_seconds": args.trial_seconds}, args.fixed_generations)
        )
    except Exception as exc:  # noqa: BLE001
        print(f"fixed-speed: skipped ({type(exc).__name__}: {exc})")
    backends = {"sqlite": sqlite_db, "postgresql": postgres_db}
    print(f"pop {args.pop}; serial evaluator; medians over generations (gen 1 excluded when possible)")
    header = (
        f"{'problem':<12} {'store':<10} {'eval s/gen':>10} {'outside s/gen':>13} {'ms/eval':>8} "
        f"{'pymoo ms/gen':>12} {'ratio':>8}"
    )
    print(header)
    print("-" * len(header))
    for name, base, gens in cases:
        spec = {**base, "pop_size": args.pop, "generations": gens, "seed": 1}
        pymoo_s = pymoo_only_overhead(spec, max(gens, 5))
        for backend in args.backends.split(","):
            try:
                with backends[backend]() as url:
                    rows = run(url, spec)
            except Exception as exc:  # noqa: BLE001
                print(f"{name:<12} {backend:<10} skipped: {type(exc).__name__}: {str(exc).splitlines()[0]}")
                continue
            use = rows[1:] if len(rows) > 1 else rows
            ev = statistics.median(e for _, e, _ in use)
            out = statistics.median(w - e for w, e, _ in use)
            n = statistics.median(k for _, _, k in use)
            print(
                f"{name:<12} {backend:<10} {ev:>10.3f} {out:>13.4f} {1000 * out / n:>8.3f} "
                f"{1000 * pymoo_s:>12.1f} {out / ev:>8.2%}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
