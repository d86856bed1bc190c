"""Run the job runner inside another process (e.g. `catgait serve`) on a background thread."""

from __future__ import annotations

import logging
import threading

from service.runner.runner import JobRunner
from service.settings import Settings
from service.storage.engine import get_engine, session_factory
from service.storage.migrate import ensure_current
from workers.base import Evaluator

log = logging.getLogger("catgait.runner")


class RunnerThread(threading.Thread):
    """A daemon thread running `JobRunner.run_forever()`; `stop()` lets the current evaluation finish,
    returns the running job to the queue and joins."""

    def __init__(self, runner: JobRunner) -> None:
        super().__init__(name="catgait-runner", daemon=True)
        self.runner = runner
        self.error: BaseException | None = None

    def run(self) -> None:
        try:
            self.runner.run_forever()
        except BaseException as exc:  # surfaced through .error for the host process
            self.error = exc
            log.exception("runner thread died")

    def stop(self, timeout: float | None = 30.0) -> None:
        self.runner.stop()
        if self.is_alive():
            self.join(timeout)


def make_runner(settings: Settings, evaluator: Evaluator) -> JobRunner:
    """A runner for `settings.db_url` (which must be migrated to head) using `evaluator`."""
    engine = get_engine(settings.db_url)
    ensure_current(engine)
    return JobRunner(
        sessions=session_factory(engine),
        evaluator=evaluator,
        owner=settings.runner_id,
        lease_seconds=settings.lease_seconds,
        heartbeat_seconds=settings.heartbeat_seconds,
        poll_seconds=settings.poll_seconds,
    )


def start_runner_thread(settings: Settings, evaluator: Evaluator) -> RunnerThread:
    """Start claiming and running jobs in the background; call `.stop()` on shutdown."""
    thread = RunnerThread(make_runner(settings, evaluator))
    thread.start()
    return thread
