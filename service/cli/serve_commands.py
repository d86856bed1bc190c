"""`catgait serve`: the API + dashboard + job runner + local Ray in one process, one command.

With no options it uses an SQLite file in the working directory (migrated on start, like `catgait db
upgrade`), starts a private local Ray for evaluation, and listens on 127.0.0.1:8000. `catgait worker`
(a Ray worker node joining a cluster) is registered here too, by `_register_worker`.
"""

from __future__ import annotations

import argparse
import logging
import signal
import socket
from typing import Any

from pydantic import ValidationError

from service.cli import CLIError
from service.settings import Settings

log = logging.getLogger("catgait.serve")


def register(subparsers: argparse._SubParsersAction) -> None:
    _register_serve(subparsers)
    worker = globals().get("_register_worker")  # the Ray worker node command lives here too
    if worker is not None:
        worker(subparsers)


# ------------------------------------------------------------------------------------------- serve


def _register_serve(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("serve", help="API + dashboard + job runner + local Ray (SQLite here by default)")
    p.add_argument("--db", help="database URL (default: CATGAIT_DB_URL or sqlite:///catgait.sqlite)")
    p.add_argument("--ray-address", help="join this Ray cluster instead of starting a local one")
    p.add_argument("--cpus", type=int, help="CPUs of the local Ray / process pool (default: all)")
    p.add_argument("--host", help="interface to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=int, help="port (default 8000; 0 picks a free one)")
    p.add_argument("--evaluator", choices=("ray", "pool", "serial"), default="ray",
                   help="how the runner evaluates genomes (default ray)")
    p.add_argument("--no-runner", action="store_true", help="API only; jobs are run by `catgait run-job` elsewhere")
    p.add_argument("--log-level", default="info", choices=("debug", "info", "warning", "error"))
    p.set_defaults(func=cmd_serve)


def _settings(args: argparse.Namespace) -> Settings:
    overrides = {
        k: v
        for k, v in {"db_url": args.db, "ray_address": args.ray_address, "cpus": args.cpus,
                     "host": args.host, "port": args.port}.items()
        if v is not None
    }
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        first = exc.errors()[0]
        field = ".".join(str(p) for p in first.get("loc", ()))
        raise CLIError(f"invalid setting {field}: {first.get('msg')}") from None


def _bind(host: str, port: int) -> socket.socket:
    """Bind before starting anything heavy, so a busy port is one clear line, not a traceback."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise CLIError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(2048)
    sock.set_inheritable(True)
    return sock


def build_evaluator(kind: str, settings: Settings) -> tuple[Any, list[Any]]:
    """(evaluator, things to close on shutdown, last first). `ray` connects to Ray now (a local one by
    default) so that a broken cluster is reported before the server starts; it falls back to the
    process pool, with a log line, only if the Ray evaluator is not installed."""
    from workers.local import ProcessPoolEvaluator, SerialEvaluator

    if kind == "serial":
        return SerialEvaluator(), []
    if kind == "ray":
        try:
            from workers.cluster import connect_ray
            from workers.ray_evaluator import RayEvaluator
        except ImportError as exc:
            log.warning("Ray evaluator not available (%s); evaluating on a local process pool instead", exc)
        else:
            try:
                conn = connect_ray(settings.ray_address, None if settings.ray_address else settings.cpus)
            except Exception as exc:  # noqa: BLE001 - one line for the user
                where = settings.ray_address or "a local Ray"
                first = (str(exc).splitlines() or [""])[0]
                raise CLIError(f"cannot start or join {where}: {type(exc).__name__}: {first}") from None
            log.info("Ray: %s (%s)", conn.address, "local" if conn.started_local else "cluster")
            evaluator = RayEvaluator(chunk_size=1 if settings.ray_node_dispatch else settings.ray_chunk_size,
                                     node_dispatch=settings.ray_node_dispatch)
            return evaluator, [evaluator, conn]
    evaluator = ProcessPoolEvaluator(processes=settings.cpus)
    return evaluator, [evaluator]


class _Stop(Exception):
    """SIGTERM after uvicorn's graceful shutdown."""


def _raise_stop(_signum: int, _frame: object) -> None:
    raise _Stop


def _display_host(host: str) -> str:
    return "127.0.0.1" if host in ("0.0.0.0", "", "::") else (f"[{host}]" if ":" in host else host)


def cmd_serve(args: argparse.Namespace) -> int:
    settings = _settings(args)
    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    sock = _bind(settings.host, settings.port)  # a busy port is reported before the app (and PyBullet) load

    import uvicorn

    from service.main import create_app
    from service.runner.background import start_runner_thread
    from service.storage.migrate import upgrade

    closers: list[Any] = []
    runner = None
    try:
        try:
            upgrade(settings.db_url)
        except Exception as exc:  # noqa: BLE001
            raise CLIError(f"cannot migrate the database: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
        app = create_app(settings, freeze_heap=True)
        if not args.no_runner:
            evaluator, closers = build_evaluator(args.evaluator, settings)
            runner = start_runner_thread(settings, evaluator)
        if not settings.api_token and settings.host not in ("127.0.0.1", "localhost", "::1"):
            log.warning("listening on %s without CATGAIT_API_TOKEN: anyone who can reach this port can submit, "
                        "pause and cancel jobs", settings.host)
        port = sock.getsockname()[1]
        url = f"http://{_display_host(settings.host)}:{port}"
        print(f"catgait: serving {url}  (dashboard {url}/ · API {url}/api/jobs · docs {url}/docs)", flush=True)
        print(f"catgait: database {app.state.cache_ns}; runner "
              f"{'off' if runner is None else args.evaluator}; token {'required' if settings.api_token else 'off'}",
              flush=True)
        config = uvicorn.Config(app, log_level=args.log_level, access_log=args.log_level == "debug",
                                timeout_graceful_shutdown=10)
        # uvicorn re-raises the SIGINT/SIGTERM it shut down on; both end here, so cleanup below runs
        previous = signal.signal(signal.SIGTERM, _raise_stop)
        try:
            uvicorn.Server(config).run(sockets=[sock])
        except (KeyboardInterrupt, _Stop):
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
        print("catgait: server stopped; stopping the runner (a job in progress goes back to the queue)", flush=True)
    finally:
        if runner is not None:
            runner.stop()
        for c in closers:
            try:
                c.close()
            except Exception:  # shutting down: report, continue
                log.warning("error while closing %r", c, exc_info=True)
        sock.close()
    return 0


# --------------------------------------------------------------------------------------------------- worker


def _register_worker(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("worker", help="run a Ray worker node that joins a cluster (foreground)")
    p.add_argument("--address", required=True, metavar="HEAD:PORT", help="the Ray head's GCS address")
    p.add_argument("--cpus", type=int, help="CPUs this node offers (default: all of this machine's)")
    p.add_argument("--temp-dir", help="Ray's files on this node (default: Ray's, under the system temp dir)")
    p.set_defaults(func=_cmd_worker)


def _cmd_worker(args: argparse.Namespace) -> int:
    """`ray start --address ... --block` with this interpreter's Ray, so its workers import this catgait."""
    from workers.cluster import check_head_reachable, start_worker_node

    if args.cpus is not None and args.cpus < 1:
        raise CLIError(f"--cpus must be at least 1, got {args.cpus}")
    host, _, port = args.address.rpartition(":")
    if not host or not port.isdigit():
        raise CLIError(f"--address must be HEAD:PORT, got {args.address!r}")
    try:
        check_head_reachable(args.address)
    except ConnectionError as exc:
        raise CLIError(str(exc)) from None
    return start_worker_node(args.address, args.cpus, args.temp_dir)
