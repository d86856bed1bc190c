"""Where a members-table request's time goes, in process: the read with every whole metrics document
decoded in Python and then picked (the definition) against the asked metrics extracted by the
database, and building plus dumping the response as FastAPI does (a returned model instance is not
re-validated, only dumped by pydantic in Rust).

    nice -n 10 .venv/bin/python benchmarks/members_read.py --db sqlite:///thesis.sqlite
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from pydantic import TypeAdapter

from service.api.schemas import MembersOut
from service.api.views import members_out
from service.storage import reads
from service.storage.engine import get_engine, session_factory


def timed(f: Callable[[], Any], n: int) -> str:
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t)
    ts.sort()
    return f"median {1000 * statistics.median(ts):7.1f} ms, max {1000 * ts[-1]:7.1f} ms"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True)
    ap.add_argument("--job", type=int, default=1)
    ap.add_argument("--gen", type=int, default=None, help="default: the latest committed")
    ap.add_argument("--metrics", default="mean_speed,stride_frequency,stride_length,fell")
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args(argv)
    keys = args.metrics.split(",")
    ta = TypeAdapter(MembersOut)
    with session_factory(get_engine(args.db))() as s:
        job = reads.get_job(s, job_id=args.job)
        pop = reads.get_population(s, job_id=args.job, gen=args.gen, with_x=False)
        print(f"job {args.job} generation {pop.gen}: {len(pop.F)} members, metrics {keys}")

        def whole_then_pick() -> None:
            evs = reads.evaluations_by_key(s, job_id=args.job, keys=pop.origin)
            [reads.pick_metrics(ev.metrics, keys) for ev in evs.values()]

        def response() -> bytes:
            return ta.dump_json(ta.validate_python(members_out(s, job, pop, keys), from_attributes=True))

        rows = [
            ("read, whole documents decoded, then picked", whole_then_pick),
            ("read, asked metrics extracted by the database", lambda: reads.evaluations_by_key(
                s, job_id=args.job, keys=pop.origin, metric_keys=keys)),
            ("whole response (job, population, read, models, dump_json)", response),
        ]
        for name, f in rows:
            f()
            print(f"{name:<62} {timed(f, args.repeats)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
