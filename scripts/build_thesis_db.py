"""Build a thesis-sized job directly through the storage layer: cpg-gru genomes (2407 genes),
population 1000, up to 2000 committed generations, with the retention policy applied as the runner
applies it (every generation's offspring stored before "evaluation", then committed; genomes kept
for generation 1, every K-th one, the newest population and the Pareto archive).

No rollouts and no NSGA-II: each generation's genomes are a drifting Gaussian cloud inside the
bounds, objectives a front that improves with the generation, constraints mostly satisfied, and
every evaluation row carries the metrics dictionary of a real measured cpg-gru rollout
(`benchmarks/data/rollouts_cpg-gru.json`), so rows have their real size. Survivors are the
generation's offspring, ranked and crowded as NSGA-II would rank them. What the readers see (F, G,
CV, rank, crowding, origin, counters, archive, retention) is shaped exactly like a real run's.

    nice -n 15 .venv/bin/python scripts/build_thesis_db.py --db postgresql://…/catgait_thesis \\
        --generations 2000 --budget-s 1800

With `--budget-s` the build stops after that many seconds at a generation boundary; the job is then
left `paused` with what was committed (and the script says how far it got). `--resume JOB` carries
on from the job's last committed generation: generation g's data depend only on (seed, g) (the
drifting centre is replayed from its own stream), so a resumed build writes exactly what an
uninterrupted one would have.

Speed on PostgreSQL: the builder's session runs with `synchronous_commit = off` (a crash loses at
most the last commits, which `--resume` redoes; nothing else reads the database meanwhile), and
every `--vacuum-every` generations it VACUUMs the generations table, so the TOAST space of the
genome blobs retention nulls is reused instead of growing the database by 2 × 19 MB per
generation when autovacuum is off.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from pymoo.operators.survival.rank_and_crowding.metrics import calc_crowding_distance
from pymoo.util.nds.non_dominated_sorting import NonDominatedSorting

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sqlalchemy import delete, text, update  # noqa: E402
from sqlalchemy.orm import Session  # noqa: E402

from service.jobs.spec import validate_job  # noqa: E402
from service.jobs.state import AlgorithmState  # noqa: E402
from service.runner.archive import Archive  # noqa: E402
from service.storage import generations as gen_store  # noqa: E402
from service.storage import reads  # noqa: E402
from service.storage import repository as repo  # noqa: E402
from service.storage.engine import get_engine, session_factory  # noqa: E402
from service.storage.migrate import upgrade  # noqa: E402
from service.storage.models import EvaluationRow, GenerationRow, JobRow  # noqa: E402

OWNER = "thesis-db-builder"


def rank_and_crowding(F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    fronts = NonDominatedSorting().do(F)
    rank = np.empty(len(F), dtype=np.int64)
    crowd = np.empty(len(F), dtype=np.float64)
    for r, front in enumerate(fronts):
        rank[front] = r
        crowd[front] = calc_crowding_distance(F[front])
    return rank, crowd


def synthetic_generation(
    rng: np.random.Generator, gen: int, centre: np.ndarray, xl: np.ndarray, xu: np.ndarray, pop: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Genomes around a drifting centre; a torque / speed-error front that improves with `gen`."""
    width = xu - xl
    X = np.clip(centre + 0.01 * width * rng.standard_normal((pop, len(xl))), xl, xu)
    u = rng.random(pop)
    scale = 1.0 + 4.0 / np.sqrt(gen)
    F = np.column_stack([scale * (20.0 + 30.0 * u), scale * (0.05 + 0.3 * (1.0 - u) ** 2)])
    F *= 1.0 + 0.2 * rng.random((pop, 1))
    G = np.column_stack([-rng.random(pop), rng.normal(-0.1, 0.05, pop), -rng.random(pop)])
    G[rng.random(pop) < 0.05, 0] = 0.5  # a few falls
    return X, F, G


def centres(seed: int, xl: np.ndarray, xu: np.ndarray, upto: int) -> np.ndarray:
    """The drifting centre after generation `upto` (a random walk on its own stream, so any
    generation's centre is reproducible without the generations before it being rebuilt)."""
    rng = np.random.default_rng([seed, 0])
    centre = xl + rng.random(len(xl)) * (xu - xl)
    for _ in range(upto):
        centre = np.clip(centre + 0.002 * (xu - xl) * rng.standard_normal(len(xl)), xl, xu)
    return centre


def _fast_session(s: Session) -> None:
    """No wait for the disk on each commit: a crash loses at most the last commits (`--resume`)."""
    dialect = s.get_bind().dialect.name
    if dialect == "postgresql":
        s.execute(text("SET synchronous_commit = off"))
    elif dialect == "sqlite":
        s.execute(text("PRAGMA synchronous = OFF"))
    s.commit()


def _vacuum(url: str) -> None:
    """VACUUM the generations table (outside a transaction) so pruned genome TOAST is reused."""
    engine = get_engine(url)
    if engine.dialect.name != "postgresql":
        return
    with engine.connect().execution_options(isolation_level="AUTOCOMMIT") as conn:
        conn.execute(text("VACUUM generations"))


def build(url: str, *, generations: int, pop: int, keep_every_k: int, seed: int, budget_s: float | None,
          resume: int | None = None, vacuum_every: int = 25, until: int | None = None) -> int:
    upgrade(url)
    sessions = session_factory(get_engine(url))
    records = json.loads((REPO / "benchmarks" / "data" / "rollouts_cpg-gru.json").read_text())["records"]
    from catgait_core.problems.registry import make_problem

    problem = make_problem("cpg-gru")
    xl, xu = np.asarray(problem.xl, float), np.asarray(problem.xu, float)
    with sessions() as s:
        if resume is None:
            spec = {"problem": "cpg-gru", "pop_size": pop, "generations": generations, "seed": seed,
                    "keep_every_k": keep_every_k}
            job_id = repo.create_job(s, job=validate_job(spec), name=f"thesis-scale {generations}x{pop}").id
            archive = Archive.empty(problem.n_obj, problem.n_constr)
            first = 1
        else:
            job = reads.get_job(s, job_id=resume)
            job_id, first = job.id, job.generations_done + 1
            js = job.job_spec
            generations, pop, keep_every_k, seed = js.generations, js.pop_size, js.keep_every_k, js.seed
            # paused by --budget-s, or still leased to a builder that was killed: take it back
            s.execute(update(JobRow).where(JobRow.id == job_id)
                      .values(status="queued", lease_owner=None, lease_expires_at=None, finished_at=None))
            s.execute(delete(GenerationRow).where(GenerationRow.job_id == job_id, GenerationRow.state == "pending"))
            s.execute(delete(EvaluationRow).where(EvaluationRow.job_id == job_id, EvaluationRow.gen >= first))
            s.commit()
            keys, aF, aG = reads.load_archive_objectives(s, job_id=job_id)
            archive = Archive(keys, aF.reshape(len(keys), problem.n_obj), aG.reshape(len(keys), problem.n_constr))
        assert repo.claim_job(s, owner=OWNER, lease_seconds=10 * 86400, job_id=job_id) is not None
    centre = centres(seed, xl, xu, first - 1)
    walk = np.random.default_rng([seed, 0])
    walk.random(len(xl))
    for _ in range(first - 1):
        walk.standard_normal(len(xl))
    t_start = time.perf_counter()
    done = first - 1
    with sessions() as s:
        _fast_session(s)
        for gen in range(first, generations + 1):
            if budget_s is not None and time.perf_counter() - t_start > budget_s or until is not None and gen > until:
                break
            t0 = time.perf_counter()
            rng = np.random.default_rng([seed, gen])
            centre = np.clip(centre + 0.002 * (xu - xl) * walk.standard_normal(len(xl)), xl, xu)
            X, F, G = synthetic_generation(rng, gen, centre, xl, xu, pop)
            keep = gen == 1 or gen % keep_every_k == 0
            gen_store.store_offspring(s, job_id=job_id, owner=OWNER, gen=gen, x=X, keep_genomes=keep)
            gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=range(pop))
            picks = rng.integers(0, len(records), pop)
            items = [
                {"job_id": job_id, "gen": gen, "index": i, "f": F[i], "g": G[i],
                 "metrics": records[int(picks[i])]["metrics"], "attempts": 1,
                 "duration_s": float(records[int(picks[i])]["duration_s"]), "worker": f"node{i % 64}:{1000 + i % 16}"}
                for i in range(pop)
            ]
            gen_store.store_evaluations(s, items)
            CV = np.maximum(G, 0.0).sum(axis=1, keepdims=True)
            rank, crowd = rank_and_crowding(F)
            state = AlgorithmState(
                gen=gen, X=X, F=F, G=G, CV=CV, rank=rank, crowding=crowd,
                origin=np.column_stack([np.full(pop, gen), np.arange(pop)]).astype(np.int64),
                rng_state=rng.bit_generator.state, n_iter=gen + 1, n_eval=gen * pop,
            )
            change = archive.update(gen=gen, X=X, F=F, G=G, cap=pop, failed=CV.reshape(-1) > 0)
            gen_store.commit_generation(
                s, job_id=job_id, owner=OWNER, state=state, archive=change,
                wall_s=time.perf_counter() - t0, eval_s=0.0,
            )
            done = gen
            if vacuum_every and gen % vacuum_every == 0:
                _vacuum(url)
            if gen % 50 == 0 or gen == first:
                el = time.perf_counter() - t_start
                print(f"gen {gen}: {time.perf_counter() - t0:.2f} s, {el:.0f} s total, "
                      f"{el / (gen - first + 1):.2f} s/gen", flush=True)
        repo.release_job(s, job_id=job_id, owner=OWNER, status="completed" if done == generations else "paused")
    el = time.perf_counter() - t_start
    print(f"job {job_id}: {done} generations of {generations} ({done - first + 1} in this run, {el:.0f} s, "
          f"{el / max(done - first + 1, 1):.2f} s/gen)")
    return job_id


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", required=True, help="database URL (PostgreSQL recommended)")
    ap.add_argument("--generations", type=int, default=2000)
    ap.add_argument("--pop", type=int, default=1000)
    ap.add_argument("--keep-every-k", type=int, default=200, help="retention keyframe interval")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--budget-s", type=float, default=None, help="stop after this many seconds")
    ap.add_argument("--resume", type=int, default=None, metavar="JOB",
                    help="continue job JOB from its last committed generation (its spec wins)")
    ap.add_argument("--until", type=int, default=None, metavar="GEN", help="stop after committing generation GEN")
    ap.add_argument("--vacuum-every", type=int, default=25, help="PostgreSQL: VACUUM every N generations (0: never)")
    args = ap.parse_args(argv)
    if args.generations < 1 or args.pop < 4 or args.keep_every_k < 1:
        print("build_thesis_db: --generations >= 1, --pop >= 4, --keep-every-k >= 1", file=sys.stderr)
        return 2
    try:
        build(args.db, generations=args.generations, pop=args.pop, keep_every_k=args.keep_every_k, seed=args.seed,
              budget_s=args.budget_s, resume=args.resume, vacuum_every=args.vacuum_every,
              until=args.until)
    except repo.JobNotFound as exc:
        print(f"build_thesis_db: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
