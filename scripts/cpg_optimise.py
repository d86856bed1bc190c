"""Queue a cpg-gru NSGA-II job started from an initialised genome, its first population spread around it.

    .venv/bin/python scripts/cpg_optimise.py GENOME.json --db sqlite:///cpg.sqlite [--pop 24]
        [--generations 12] [--profile 0.3:0.5:8] [--seed-spread 0.002] [--seed 1]
    nice -n 10 .venv/bin/catgait run-job --db sqlite:///cpg.sqlite --job ID      # then run it
    .venv/bin/catgait report ID --db sqlite:///cpg.sqlite --out DIR              # Fig. 16, side by side

GENOME.json is an `init-cpg` output (its period model goes into the job). Generation 1 holds the
genome itself (member 0) and pop − 1 copies with Gaussian noise of `seed-spread` × each gene's range
(`seed_with_reference` + `seed_spread`, drawn from the job's own generator). Prints the job id.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from catgait_core.cpg import genome as cg
from service.jobs.spec import validate_job
from service.storage import repository as repo
from service.storage.engine import dispose_engines, get_engine, session_factory
from service.storage.migrate import upgrade


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("genome")
    ap.add_argument("--db", required=True)
    ap.add_argument("--pop", type=int, default=24)
    ap.add_argument("--generations", type=int, default=12)
    ap.add_argument("--profile", default="0.3:0.5:8", help="V0:V1:SECONDS of the trial")
    ap.add_argument("--seed-spread", type=float, default=0.002)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--crossover-prob", type=float, default=0.9)
    ap.add_argument("--mutation-prob", type=float, default=1.0)
    args = ap.parse_args()
    data = json.loads(Path(args.genome).read_text())
    x = cg.from_dict(data)
    start, end, seconds = (float(v) for v in args.profile.split(":"))
    spec = {"problem": "cpg-gru", "pop_size": args.pop, "generations": args.generations, "seed": args.seed,
            "seed_with_reference": True, "seed_spread": args.seed_spread, "trial_seconds": seconds,
            "crossover_prob": args.crossover_prob, "mutation_prob": args.mutation_prob, "keep_every_k": 1,
            "problem_config": {"speed_start": start, "speed_end": end, **cg.problem_config_of(data),
                               "init_genome": [float(v) for v in x]}}
    upgrade(args.db)
    with session_factory(get_engine(args.db))() as s:
        job_id = repo.create_job(s, job=validate_job(spec), name=f"cpg-gru from {Path(args.genome).name}").id
    dispose_engines()
    print(job_id)


if __name__ == "__main__":
    main()
