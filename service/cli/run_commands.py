"""`catgait run-job`: run the job runner in the foreground (what tests start and SIGKILL)."""

from __future__ import annotations

import argparse
import logging
import signal
import sys

from service.cli import CLIError
from service.settings import Settings


def _evaluator(kind: str, workers: int | None, ray_address: str | None = None,  # type: ignore[no-untyped-def]
               chunk_size: int = 1, node_dispatch: bool = False):
    from workers.local import ProcessPoolEvaluator, SerialEvaluator

    if kind == "serial":
        return SerialEvaluator()
    if kind == "pool":
        return ProcessPoolEvaluator(processes=workers)
    if kind == "ray":
        try:
            from workers.ray_evaluator import RayEvaluator  # type: ignore[import-not-found]
        except ImportError as exc:
            raise CLIError(f"the ray evaluator is not available: {exc}") from None
        return RayEvaluator(address=ray_address, chunk_size=chunk_size, node_dispatch=node_dispatch)
    raise CLIError(f"unknown evaluator {kind!r}")


def _run(args: argparse.Namespace) -> int:
    from service.runner.runner import JobRunner
    from service.storage import reads
    from service.storage import repository as repo
    from service.storage.engine import get_engine, session_factory
    from service.storage.migrate import SchemaNotCurrent, ensure_current

    overrides = {
        k: v
        for k, v in {
            "db_url": args.db,
            "lease_seconds": args.lease_seconds,
            "heartbeat_seconds": args.heartbeat_seconds,
            "poll_seconds": args.poll_seconds,
            "runner_id": args.owner,
        }.items()
        if v is not None
    }
    settings = Settings(**overrides)
    if args.lease_seconds is not None and args.heartbeat_seconds is None:
        settings.heartbeat_seconds = min(settings.heartbeat_seconds, settings.lease_seconds / 3)
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s"
    )
    try:
        engine = get_engine(settings.db_url)
        ensure_current(engine)
    except SchemaNotCurrent as exc:
        raise CLIError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001
        raise CLIError(f"cannot open the database: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    sessions = session_factory(engine)
    if args.job is not None:
        with sessions() as s:
            try:
                reads.get_job(s, job_id=args.job)
            except repo.JobNotFound as exc:
                raise CLIError(str(exc)) from None
    if args.ray_address is not None and args.evaluator != "ray":
        raise CLIError("--ray-address applies to --evaluator ray only")
    if args.ray_chunk is not None and args.evaluator != "ray":
        raise CLIError("--ray-chunk applies to --evaluator ray only")
    if args.ray_chunk is not None and args.ray_chunk < 1:
        raise CLIError(f"--ray-chunk must be at least 1, got {args.ray_chunk}")
    if args.ray_node_dispatch and args.evaluator != "ray":
        raise CLIError("--ray-node-dispatch applies to --evaluator ray only")
    node_dispatch = args.ray_node_dispatch or (args.evaluator == "ray" and settings.ray_node_dispatch)
    chunk = args.ray_chunk if args.ray_chunk is not None else settings.ray_chunk_size
    if node_dispatch and chunk > 1:
        raise CLIError("--ray-chunk and --ray-node-dispatch exclude each other (a node gets its whole share at once)")
    evaluator = _evaluator(args.evaluator, args.workers, args.ray_address, chunk, node_dispatch)
    runner = JobRunner(
        sessions=sessions,
        evaluator=evaluator,
        owner=settings.runner_id,
        lease_seconds=settings.lease_seconds,
        heartbeat_seconds=settings.heartbeat_seconds,
        poll_seconds=settings.poll_seconds,
        on_generation=(lambda j, g: print(f"job {j} generation {g} committed", flush=True)) if args.verbose else None,
    )
    signal.signal(signal.SIGTERM, lambda *_: runner.stop())  # graceful: finish the evaluation, requeue
    try:
        results = runner.run_forever(job_id=args.job, once=args.once)
    except KeyboardInterrupt:
        runner.stop()
        raise
    finally:
        close = getattr(evaluator, "close", None)
        if close is not None:
            close()
    for r in results:
        print(f"job {r.job_id}: {r.outcome} after {r.generations_run} generation(s)", flush=True)
    failed = [r for r in results if r.outcome == "failed"]
    if failed:
        sys.stderr.write(f"catgait: job {failed[0].job_id} failed: {(failed[0].error or '').splitlines()[0]}\n")
        return 1
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("run-job", help="run queued jobs in the foreground (the NSGA-II runner)")
    p.add_argument("--db", help="database URL (default: CATGAIT_DB_URL or sqlite:///catgait.sqlite)")
    p.add_argument("--job", type=int, help="work only on this job; exit when it is finished")
    p.add_argument("--evaluator", choices=("serial", "pool", "ray"), default="serial")
    p.add_argument("--workers", type=int, help="processes for the pool evaluator")
    p.add_argument("--ray-address", metavar="HOST:PORT",
                   help="with --evaluator ray: join this Ray cluster (default: start a private local Ray)")
    p.add_argument("--ray-chunk", type=int, metavar="N",
                   help="ray evaluator: up to N evaluations per actor call (default: CATGAIT_RAY_CHUNK_SIZE or 1)")
    p.add_argument("--ray-node-dispatch", action="store_true",
                   help="ray evaluator: one actor per node running its share on a local process pool, results "
                        "streamed back in batches (default: CATGAIT_RAY_NODE_DISPATCH or off)")
    p.add_argument("--lease-seconds", type=float)
    p.add_argument("--heartbeat-seconds", type=float)
    p.add_argument("--poll-seconds", type=float)
    p.add_argument("--owner", help="lease owner name (default host:pid:random)")
    p.add_argument("--once", action="store_true", help="run at most one job, exit if none is claimable")
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=_run)
