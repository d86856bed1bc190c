"""Cluster scale by simulation: the real runner, real PostgreSQL and the real Ray evaluator code, on
64 / 256 / 1024 simulated workers whose evaluations take the time real rollouts take.

What is real: `JobRunner` (lease, heartbeat, ask -> store offspring -> dispatch -> store every result
-> tell -> commit), NSGA-II (pymoo) at the given population and genome size, PostgreSQL through the
storage layer, and `RayEvaluator`'s dispatch/streaming loop on a local Ray. What is simulated: the
rollout itself. `workers.simulated.SimulatedRayEvaluator` serves each simulated worker as a slot of a
few async Ray actors; a slot sleeps for the duration of a real measured rollout
(`benchmarks/data/rollouts_<problem>.json`, made by `benchmarks/measure_rollouts.py`) and returns
that rollout's objectives, constraints and metrics. 43 genes run the fixed-speed problem, 2407 the
cpg-gru problem, each with its own measured distribution.

Figures (over all generations of the run; "span" = from the first generation's ask until the job
completes, so every generation's commit and lease renewal is in it):
- busy: Σ simulated rollout seconds / (workers × span);
- coord_frac: (span − Σ time waiting for results) / span, i.e. ask, lease renewal, offspring insert,
  result hand-off, tell (survival), archive and commit, as a fraction of the wall time;
  `coord_frac_rows` is the same over the generations' recorded wall times, which end before their
  own commit (what this benchmark printed as coord_frac before the commit could run behind the ask);
- results_per_s: evaluations / span (what the coordinator sustained), and `capacity`: evaluations
  per second of the coordinator process's CPU time (what it could sustain if CPU-bound);
- bytes_per_gen: live bytes of this job's rows in PostgreSQL (pg_column_size) / generations;
- step_fracs: wall seconds in each coordinator step / span, and `step_cpu_ms_per_gen`: the CPU
  time of the thread that ran it, per generation. Wall minus CPU is waiting: for the database, or for
  the GIL the process's other threads hold (result writer, the commit behind the ask, Ray's).
  `flush`, `settle` and `renew` are the runner thread's waits (the writer's last results, the commit
  behind the ask, the lease); `writer` is the result writer's thread.
- stall: the fraction of the span in which no simulated rollout ran on any worker (the workers'
  own record of when each rollout started and ended): the coordinator's time on the critical path.
  `coord_frac` counts every moment the runner thread was not waiting for a result, also when it
  handled results while the workers went on (its utilisation); `stall` only what all workers
  waited for. With a barrier per generation they differ by the hand-off done during the evaluation.
- starved: the fraction of the workers' time lost because the coordinator had not yet sent enough
  work to keep every worker busy (the hosts also record when work arrives), also when only some
  workers wait; the rest of the idle time is the placement's (node dispatch fixes a node's share
  when it is sent). Printed from the end of the initial generation on (`starved_after_gen1`), and
  as `starved_steady` between the first rollout after it and the last work the job sent, with the
  once-per-job ends apart: `lead_s` (the initial generation's tell and commit to the next step's
  first rollout), the drain once everything is sent, and `tail_s` (the last rollout to the job's
  completion). `busy_steady` is the workers' busy fraction over that same window: what a job of
  thousands of steps, all steady phase, would keep busy.

    .venv/bin/python benchmarks/cluster_scale.py --workers 256 --pop 1000 --genes 2407 --generations 5

`--batch B --ask-ahead` runs the steady-state job with `ask_ahead: 1` (docs/scale.md, "The ask one
step ahead").

`--node-dispatch` runs the evaluator's node-level dispatch instead: each slot host is a node whose
slots are its rollout pool (`workers/simulated.py`), sent its share in one call, results streamed
back in batches gathered over `--linger` seconds.
"""

from __future__ import annotations

import argparse
import contextlib
import cProfile
import json
import os
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sqlalchemy import select, text

from service.jobs.spec import validate_job
from service.storage.scratch import scratch_postgres

DATA = Path(__file__).resolve().parent / "data"
PROBLEM_BY_GENES = {43: "fixed-speed", 2407: "cpg-gru"}
PHASES = {"early": ("early",), "mid": ("mid",), "late": ("late",), "all": ("early", "mid", "late")}


@dataclass
class Timers:
    """Seconds spent in named coordinator steps (wrapping the real functions): wall, and the CPU time
    of the thread that ran them. The two differ when the step waits: for the database, or for the
    GIL held by the process's other threads (result writer, a commit running behind, Ray's)."""

    total: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    cpu: dict[str, float] = field(default_factory=lambda: defaultdict(float))

    def wrap(self, owner: Any, attr: str, name: str) -> Callable[[], None]:
        original = getattr(owner, attr)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t, c = time.perf_counter(), time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                self.total[name] += time.perf_counter() - t
                self.cpu[name] += time.thread_time() - c

        setattr(owner, attr, timed)
        return lambda: setattr(owner, attr, original)


def postgres_db(keep: bool = False) -> contextlib.AbstractContextManager[str]:
    """A fresh database on the local PostgreSQL, migrated to head; dropped afterwards unless `keep`."""
    return scratch_postgres("catgait_scale", keep=keep)


def job_spec(problem: str, pop: int, generations: int, seed: int, batch: int | None = None,
             problem_config: dict[str, Any] | None = None, ask_ahead: int = 0,
             inflight: int | None = None) -> dict[str, Any]:
    """The job: `generations` generations' worth of evaluations (steady-state: in steps of `batch`,
    with `ask_ahead` each step's offspring bred one step early, `inflight` evaluations kept in flight)."""
    spec: dict[str, Any] = {"problem": problem, "pop_size": pop, "generations": generations, "seed": seed}
    if problem_config:
        spec["problem_config"] = dict(problem_config)
    if batch is not None:
        spec["steady_batch"] = batch
        spec["generations"] = 1 + -(-(generations - 1) * pop // batch)
        if ask_ahead:
            spec["ask_ahead"] = ask_ahead
        if inflight is not None:
            spec["steady_inflight"] = inflight
    if problem == "cpg-gru":
        spec["keep_every_k"] = 200  # the retention docs/storage.md recommends at this genome size
    return spec


def stored_bytes(sessions: Any, job_id: int) -> int:
    """Live bytes of the job's rows (PostgreSQL's own size of each stored row, TOAST included)."""
    total = 0
    with sessions() as s:
        for table in ("generations", "evaluations", "archive"):
            total += int(
                s.execute(
                    text(f"SELECT coalesce(sum(pg_column_size(t.*)), 0) FROM {table} t WHERE job_id = :j"),
                    {"j": job_id},
                ).scalar_one()
            )
    return total


@dataclass
class ScaleResult:
    workers: int
    pop: int
    genes: int
    generations: int
    busy: float
    coord_frac: float
    results_per_s: float
    capacity_per_s: float
    bytes_per_gen: float
    steps: dict[str, float]
    wall_s: float
    n_results: int
    job_id: int
    mode: str = "generational"
    busy_after_gen1: float = float("nan")
    wall_total_s: float = 0.0
    coord_frac_rows: float = float("nan")
    stall: float = float("nan")  # of the span, no rollout running anywhere: the cluster waits for the coordinator
    stall_after_gen1: float = float("nan")  # the same from the end of the initial generation on
    # worker time lost because the coordinator had not sent enough work, from the end of the initial
    # generation on; `_steady` between the first rollout after it and the last work sent, whose ends
    # are once per job: `lead_s` (initial generation told and committed -> first rollout of the next
    # step), the drain after the last work sent (nothing left to send), and `tail_s` (last rollout
    # -> job complete: its last tell and commit)
    starved_after_gen1: float = float("nan")
    starved_steady: float = float("nan")
    busy_steady: float = float("nan")  # busy over the same window as `starved_steady`
    lead_s: float = float("nan")
    tail_s: float = float("nan")
    step_cpu: dict[str, float] = field(default_factory=dict)  # thread CPU seconds per generation

    def line(self) -> str:
        return (
            f"mode={self.mode} workers={self.workers} pop={self.pop} genes={self.genes} "
            f"generations={self.generations} busy={self.busy:.3f} coord_frac={self.coord_frac:.4f} "
            f"results_per_s={self.results_per_s:.1f} bytes_per_gen={self.bytes_per_gen:.0f} "
            f"coord_frac_rows={self.coord_frac_rows:.4f} stall={self.stall:.4f}"
        )


def stall_fraction(spans: list[tuple[float, float]], start: float, end: float) -> float:
    """The fraction of [start, end] in which no rollout ran on any simulated worker: the time every
    worker waited for the coordinator (ask, tell, commit, dispatch: whatever was not overlapped)."""
    covered, reach = 0.0, start
    for a, b in sorted(spans):
        a, b = max(a, reach), min(b, end)
        if b > a:
            covered += b - a
            reach = b
    return 1.0 - covered / (end - start) if end > start else float("nan")


def busy_fraction(spans: list[tuple[float, float]], workers: int, start: float, end: float) -> float:
    """The fraction of the workers' time in [start, end] spent in rollouts (each span clipped to it):
    `busy` of a window, e.g. the steady phase without the job's once-per-job ends."""
    if end <= start:
        return float("nan")
    return sum(max(0.0, min(b, end) - max(a, start)) for a, b in spans) / (workers * (end - start))


def starved_fraction(arrivals: list[tuple[float, int]], spans: list[tuple[float, float]], workers: int,
                     start: float, end: float) -> float:
    """The fraction of the workers' time in [start, end] lost because the coordinator had not sent
    enough work: ∫ max(0, workers − held(t)) dt / (workers × (end − start)), where held(t) is the work
    that had arrived at the slot hosts and not finished (queued or running). Idle slots while held(t)
    ≥ workers are the placement's (a node ran out of its share while another still queued work)."""
    if end <= start:
        return float("nan")
    events = sorted([(t, k) for t, k in arrivals] + [(b, -1) for _, b in spans])
    held, lost, t_prev = 0, 0.0, start
    for t, k in events:
        if t > start:
            a, b = t_prev, min(t, end)
            if b > a:
                lost += max(0, workers - held) * (b - a)
            t_prev = max(t_prev, b)
        if t >= end:
            break
        held += k
    if end > t_prev:
        lost += max(0, workers - held) * (end - t_prev)
    return lost / (workers * (end - start))


def run_scale(
    url: str,
    *,
    workers: int,
    pop: int,
    genes: int,
    generations: int,
    phase: str = "late",
    time_scale: float = 1.0,
    hosts: int | None = None,
    seed: int = 1,
    batch: int | None = None,
    chunk: int = 1,
    profile: str | None = None,
    problem_config: dict[str, Any] | None = None,
    node_dispatch: bool = False,
    linger: float = 0.05,
    ask_ahead: int = 0,
    inflight: int | None = None,
) -> ScaleResult:
    """One simulated run on an already connected Ray (see the module docstring for the figures)."""
    import ray

    from catgait_core.problems.fixed_speed import FixedSpeedProblem
    from service.runner import algorithm, context, runner, steady, writer
    from service.storage import generations as gen_store
    from service.storage import repository as repo
    from service.storage.engine import get_engine, session_factory
    from service.storage.models import EvaluationRow, GenerationRow
    from workers.simulated import SimulatedRayEvaluator, load_records

    if genes not in PROBLEM_BY_GENES:
        raise ValueError(f"--genes must be one of {sorted(PROBLEM_BY_GENES)} (fixed-speed or cpg-gru genome)")
    problem = PROBLEM_BY_GENES[genes]
    records = load_records(DATA / f"rollouts_{problem}.json", PHASES[phase])
    assert ray.is_initialized()
    sessions = session_factory(get_engine(url))
    with sessions() as s:
        spec = job_spec(problem, pop, generations, seed, batch, problem_config, ask_ahead, inflight)
        job_id = repo.create_job(s, job=validate_job(spec)).id
    evaluator = SimulatedRayEvaluator(records, workers=workers, hosts=hosts, time_scale=time_scale, timeout_s=None,
                                      chunk_size=chunk, node_dispatch=node_dispatch, linger_s=linger)
    evaluator.wait_for_workers(timeout_s=120)
    timers = Timers()
    undo = [
        timers.wrap(algorithm.Nsga2Driver, "ask", "ask"),
        timers.wrap(algorithm.Nsga2Driver, "tell", "tell"),
        timers.wrap(steady.SteadyDriver, "ask_step", "ask"),
        timers.wrap(steady.SteadyDriver, "tell_step", "tell"),
        timers.wrap(runner.Archive, "update", "archive"),
        timers.wrap(gen_store, "store_offspring", "store_offspring"),
        timers.wrap(gen_store, "mark_dispatched", "mark_dispatched"),
        timers.wrap(gen_store, "commit_generation", "commit"),
        timers.wrap(FixedSpeedProblem, "repair", "repair"),  # inside ask
        timers.wrap(context.JobContext, "store", "handoff"),  # per result, between results
        timers.wrap(gen_store, "store_evaluations", "writer"),  # the result writer's thread
        # the runner thread waiting: for the writer's last results, a commit behind, the lease
        timers.wrap(writer.ResultWriter, "flush", "flush"),
        timers.wrap(context.JobContext, "settle", "settle"),
        timers.wrap(context.JobContext, "renew", "renew"),
    ]
    span: list[float] = []  # first generation's start, the job's completion
    gen1_end: list[float] = []  # when the initial generation (its barrier, its commit) was done

    def starts(module: Any) -> Callable[[], None]:
        original = module.run_generation

        def timed(*args: Any, **kwargs: Any) -> Any:
            span[:1] = span[:1] or [time.perf_counter()]
            try:
                return original(*args, **kwargs)
            finally:
                gen1_end[:1] = gen1_end[:1] or [time.perf_counter()]

        module.run_generation = timed
        return lambda: setattr(module, "run_generation", original)

    def completes() -> Callable[[], None]:
        original = context.JobContext.complete

        def timed(self: Any) -> Any:
            span[1:] = [time.perf_counter()]
            return original(self)

        context.JobContext.complete = timed  # type: ignore[method-assign]
        return lambda: setattr(context.JobContext, "complete", original)

    undo += [starts(runner), starts(steady), completes()]  # both steady loops start in steady.start_steady
    try:
        job_runner = runner.JobRunner(sessions=sessions, evaluator=evaluator, lease_seconds=60, heartbeat_seconds=5)
        prof = cProfile.Profile() if profile else None
        cpu0, t0 = time.process_time(), time.perf_counter()
        if prof is not None:
            prof.enable()
        res = job_runner.run_forever(job_id=job_id, once=True)
        if prof is not None:
            prof.disable()
            prof.dump_stats(profile)
        cpu, wall_total = time.process_time() - cpu0, time.perf_counter() - t0
        spans = evaluator.rollout_spans()
        arrivals = evaluator.rollout_arrivals()
    finally:
        for u in undo:
            u()
        evaluator.release()
    if not res or res[0].outcome != "completed":
        why = f"{res[0].outcome}: {res[0].error}" if res else "not claimed"
        raise RuntimeError(f"benchmark job ended {why}")
    with sessions() as s:
        gens = s.execute(
            select(GenerationRow.gen, GenerationRow.wall_s, GenerationRow.eval_s).where(GenerationRow.job_id == job_id)
        ).all()
        evs = s.execute(
            select(EvaluationRow.gen, EvaluationRow.duration_s).where(EvaluationRow.job_id == job_id)
        ).all()
    durations = [e.duration_s for e in evs]
    rows_wall = sum(g.wall_s for g in gens)
    wall = span[1] - span[0]
    coord = wall - sum(g.eval_s for g in gens)
    busy = sum(durations) / (workers * wall)
    # after the initial population (the same barrier in both modes): what a long run sees
    wall2 = sum(g.wall_s for g in gens if g.gen > 1)
    busy2 = sum(e.duration_s for e in evs if e.gen > 1) / (workers * wall2) if wall2 > 0 else float("nan")
    mode = ("generational" if batch is None else f"steady/{batch}") + ("+ahead" if ask_ahead else "")
    mode += f"+inflight{inflight}" if inflight is not None else ""
    mode += "+node" if node_dispatch else ""
    after = [a for a, _ in spans if a >= gen1_end[0]]
    first_after = min(after, default=span[1])
    last_end = max((b for _, b in spans), default=span[1])
    last_sent = max((t for t, _ in arrivals), default=span[1])  # after it the job only drains
    return ScaleResult(
        workers=workers,
        pop=pop,
        genes=genes,
        generations=generations,
        busy=busy,
        coord_frac=coord / wall,
        stall=stall_fraction(spans, span[0], span[1]),
        stall_after_gen1=stall_fraction(spans, gen1_end[0], span[1]),
        starved_after_gen1=starved_fraction(arrivals, spans, workers, gen1_end[0], span[1]),
        starved_steady=starved_fraction(arrivals, spans, workers, first_after, last_sent),
        busy_steady=busy_fraction(spans, workers, first_after, last_sent),
        lead_s=first_after - gen1_end[0],
        tail_s=span[1] - last_end,
        coord_frac_rows=sum(g.wall_s - g.eval_s for g in gens) / rows_wall,
        results_per_s=len(durations) / wall,
        capacity_per_s=len(durations) / cpu if cpu > 0 else float("inf"),
        bytes_per_gen=stored_bytes(sessions, job_id) / generations,
        steps={k: v / wall for k, v in timers.total.items()},
        step_cpu={k: v / generations for k, v in timers.cpu.items()},
        wall_s=wall,
        n_results=len(durations),
        job_id=job_id,
        mode=mode,
        busy_after_gen1=busy2,
        wall_total_s=wall_total,
    )


@contextlib.contextmanager
def local_ray(hosts: int) -> Iterator[None]:
    """A private local Ray (its own temp dir; the slot hosts need no CPU)."""
    from workers.cluster import connect_ray

    tmp = tempfile.mkdtemp(prefix="cs_", dir="/tmp")
    conn = connect_ray(None, 2, tmp, worker_niceness=0)
    try:
        yield
    finally:
        conn.close()
        shutil.rmtree(tmp, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=64)
    ap.add_argument("--pop", type=int, default=100)
    ap.add_argument("--genes", type=int, default=43, help="43 (fixed-speed) or 2407 (cpg-gru)")
    ap.add_argument("--generations", type=int, default=5)
    ap.add_argument("--phase", default="late", choices=sorted(PHASES), help="which measured rollouts to draw")
    ap.add_argument("--batch", type=int, default=None,
                    help="steady-state mode with this many results per survival step (default: generational)")
    ap.add_argument("--hosts", type=int, default=None, help="async actors serving the slots (default: workers/128)")
    ap.add_argument("--time-scale", type=float, default=1.0, help="multiply every rollout duration")
    ap.add_argument("--db", default=None, help="PostgreSQL URL (default: a fresh database, dropped after)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--chunk", type=int, default=1, help="evaluations per actor call at most (RayEvaluator chunk_size)")
    ap.add_argument("--node-dispatch", action="store_true",
                    help="node-level dispatch: each slot host is a node, sent its share in one streaming call")
    ap.add_argument("--linger", type=float, default=0.05,
                    help="with --node-dispatch: seconds a node gathers finished results into one batch")
    ap.add_argument("--ask-ahead", action="store_true",
                    help="with --batch: the job's ask_ahead option (each step's offspring bred one step early, "
                         "while the previous step is evaluated)")
    ap.add_argument("--inflight", type=int, default=None, metavar="N",
                    help="with --batch: the job's steady_inflight option (evaluations kept in flight; default pop)")
    ap.add_argument("--profile", default=None, metavar="PATH",
                    help="cProfile the runner thread (ask, tell, commit, dispatch) into PATH (pstats format)")
    ap.add_argument("--problem-config", default=None, metavar="JSON",
                    help='problem settings of the job, e.g. \'{"repair_stride": false}\' (the coordinator without '
                         "the fixed-speed stride repair, which runs in NSGA-II's ask)")
    args = ap.parse_args(argv)
    try:
        problem_config = json.loads(args.problem_config) if args.problem_config else None
    except json.JSONDecodeError as exc:
        print(f"cluster_scale: --problem-config is not JSON: {exc}", file=sys.stderr)
        return 2
    if args.chunk < 1:
        print("cluster_scale: --chunk must be at least 1", file=sys.stderr)
        return 2
    if args.node_dispatch and args.chunk > 1:
        print("cluster_scale: --chunk and --node-dispatch exclude each other", file=sys.stderr)
        return 2
    if args.linger < 0:
        print("cluster_scale: --linger must be at least 0", file=sys.stderr)
        return 2
    if args.ask_ahead and args.batch is None:
        print("cluster_scale: --ask-ahead needs --batch (steady-state mode)", file=sys.stderr)
        return 2
    if args.inflight is not None and (args.batch is None or args.inflight < args.batch):
        print("cluster_scale: --inflight needs --batch and must be at least --batch", file=sys.stderr)
        return 2
    if args.batch is not None and not 1 <= args.batch <= args.pop:
        print("cluster_scale: --batch must be between 1 and --pop", file=sys.stderr)
        return 2
    for name in ("workers", "pop", "generations"):
        if getattr(args, name) < 1:
            print(f"cluster_scale: --{name} must be at least 1", file=sys.stderr)
            return 2
    if args.genes not in PROBLEM_BY_GENES:
        print(f"cluster_scale: --genes must be one of {sorted(PROBLEM_BY_GENES)}", file=sys.stderr)
        return 2
    db = contextlib.nullcontext(args.db) if args.db else postgres_db()
    with db as url, local_ray(args.hosts or 1):
        r = run_scale(
            url,
            workers=args.workers,
            pop=args.pop,
            genes=args.genes,
            generations=args.generations,
            phase=args.phase,
            time_scale=args.time_scale,
            hosts=args.hosts,
            seed=args.seed,
            batch=args.batch,
            chunk=args.chunk,
            profile=args.profile,
            problem_config=problem_config,
            node_dispatch=args.node_dispatch,
            linger=args.linger,
            ask_ahead=int(args.ask_ahead),
            inflight=args.inflight,
        )
    steps = " ".join(f"{k}={v:.4f}" for k, v in sorted(r.steps.items()))
    print(f"load={os.getloadavg()[0]:.1f} wall_s={r.wall_s:.2f} (process {r.wall_total_s:.2f}) "
          f"results={r.n_results} busy_after_gen1={r.busy_after_gen1:.3f} stall_after_gen1={r.stall_after_gen1:.4f} "
          f"capacity_per_cpu_s={r.capacity_per_s:.0f} step_fracs: {steps}")
    cpu = " ".join(f"{k}={1000 * v:.1f}" for k, v in sorted(r.step_cpu.items()))
    print(f"step_cpu_ms_per_gen: {cpu}")
    print(f"starved_after_gen1={r.starved_after_gen1:.4f} starved_steady={r.starved_steady:.4f} "
          f"busy_steady={r.busy_steady:.3f} "
          f"lead_s={r.lead_s:.3f} tail_s={r.tail_s:.3f}")
    print(r.line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
