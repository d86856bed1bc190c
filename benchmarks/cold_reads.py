"""What a server process's first evaluations card and history cost in process, and what the commit
pays for the stored per-worker totals, on a built job (e.g. scripts/build_thesis_db.py's):

- the card read (`evaluations_out`, which never keeps anything between calls);
- the history of at most 1000 points with a fresh cache namespace each time (as a new process
  would: every point read and scored), per point;
- the commit's added step (`generations._add_final_evaluations`) for the job's newest generation,
  inside a transaction that is rolled back (the job's final generation is set one back first);
- the commit's scoring of the newest generation's convergence point (`reads.commit_reference` and
  `convergence.score_generation`), and how many generations have a stored point (the history scores
  the others itself: a database not upgraded past 0006 has none).

    nice -n 10 .venv/bin/python benchmarks/cold_reads.py --db sqlite:///thesis.sqlite
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sqlalchemy import update

from service.api.views import evaluations_out, history_out
from service.jobs import convergence
from service.storage import reads
from service.storage.engine import get_engine, session_factory
from service.storage.generations import _add_final_evaluations
from service.storage.models import JobRow


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--job", type=int, default=None, help="default: the newest job")
    ap.add_argument("--repeats", type=int, default=10)
    args = ap.parse_args(argv)
    sessions = session_factory(get_engine(args.db))
    with sessions() as s:
        job = reads.get_job(s, job_id=args.job) if args.job else reads.list_jobs(s, limit=1)[0]
        gen = job.generations_done
        card = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            evaluations_out(s, job.id)
            card.append(time.perf_counter() - t)
        print(f"job {job.id}, {gen} generations: evaluations card median {statistics.median(card) * 1e3:.1f} ms, "
              f"first {card[0] * 1e3:.1f} ms")
        for i in range(4):
            t = time.perf_counter()
            n = len(history_out(s, job.id, f"cold-reads-{i}-{time.time()}", max_points=1000).generations)
            dt = time.perf_counter() - t
            print(f"history, fresh cache: {dt * 1e3:.0f} ms for {n} points, {dt / max(n, 1) * 1e3:.2f} ms per point")
        steps = []
        for _ in range(args.repeats + 2):
            s.execute(update(JobRow).where(JobRow.id == job.id).values(evaluations_final_gen=gen - 1))
            t = time.perf_counter()
            _add_final_evaluations(s, job_id=job.id, gen=gen, in_flight=None)
            steps.append(time.perf_counter() - t)
            assert reads.get_job(s, job_id=job.id).evaluations_final_gen == gen
            s.rollback()
        scoring = []
        objectives = reads.generation_objectives(s, job_id=job.id, gen=gen)
        assert objectives is not None
        F, CV = objectives
        for _ in range(args.repeats + 2):
            t = time.perf_counter()
            convergence.score_generation(F, CV, reads.commit_reference(s, job_id=job.id, gen=gen, F=F, CV=CV))
            scoring.append(time.perf_counter() - t)
        points = reads.history_points(s, job_id=job.id)
        print(f"stored points: {sum(p.point is not None for p in points)} of {len(points)} generations; "
              f"scoring one at commit (population {len(CV)}): median {statistics.median(scoring[2:]) * 1e3:.2f} ms")
        workers = len(reads.final_worker_throughput(s, job_id=job.id))
        step = statistics.median(steps[2:])
        print(f"commit step for generation {gen} ({workers} workers): median {step * 1e3:.1f} ms, "
              f"max {max(steps[2:]) * 1e3:.1f} ms of {len(steps) - 2} (the first two dropped: statements compiled)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
