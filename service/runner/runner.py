"""The job runner: claim a job, then ask -> store offspring -> evaluate what is missing -> store each
result -> tell -> commit, one generation at a time, until done, paused, cancelled or the lease is lost.

Everything a generation needs is in the database before it is used, so SIGKILL at any instant loses
at most the evaluations in flight: a restarted runner restores the last committed generation, asks
again (getting the very same offspring, which is checked), and evaluates only what has no result.
"""

from __future__ import annotations

import logging
import os
import secrets
import socket
import threading
import traceback
from collections.abc import Callable
from contextlib import closing

from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from catgait_core.problems.registry import make_problem
from service.runner.ahead import run_ahead
from service.runner.algorithm import Nsga2Driver
from service.runner.archive import Archive
from service.runner.context import Heartbeat, JobContext, RunResult
from service.runner.generation import run_generation
from service.runner.steady import run_steady
from service.runner.writer import ResultWriter
from service.storage import reads
from service.storage import repository as repo
from workers.base import Evaluator, EvaluatorUnavailable, ProblemSpec

log = logging.getLogger("catgait.runner")


def default_owner() -> str:
    """Lease owner name: unique per runner instance, readable in the jobs table."""
    return f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"


class JobRunner:
    """Runs claimed jobs with one evaluator. Thread-compatible: `stop()` may be called from any thread."""

    def __init__(
        self,
        *,
        sessions: sessionmaker[Session],
        evaluator: Evaluator,
        owner: str | None = None,
        lease_seconds: float = 30.0,
        heartbeat_seconds: float = 5.0,
        poll_seconds: float = 1.0,
        on_generation: Callable[[int, int], None] | None = None,
    ) -> None:
        if heartbeat_seconds >= lease_seconds:
            raise ValueError("heartbeat_seconds must be shorter than lease_seconds")
        self.sessions = sessions
        self.evaluator = evaluator
        self.owner = owner or default_owner()
        self.lease_seconds = lease_seconds
        self.heartbeat_seconds = heartbeat_seconds
        self.poll_seconds = poll_seconds
        self.on_generation = on_generation
        self._stop = threading.Event()

    def stop(self) -> None:
        """Ask the runner to stop after the evaluation in progress; its job goes back to the queue."""
        self._stop.set()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # ------------------------------------------------------------------------------------------ loop

    def run_forever(self, *, job_id: int | None = None, once: bool = False) -> list[RunResult]:
        """Claim and run jobs until stopped. With `once`, return after one job (or none claimable);
        with `job_id`, work only on that job and return when it is finished (completed/cancelled/failed)."""
        results: list[RunResult] = []
        released = True  # nothing held before the first job
        while not self._stop.is_set():
            try:
                with self.sessions() as s:
                    job = repo.claim_job(s, owner=self.owner, lease_seconds=self.lease_seconds, job_id=job_id)
                    terminal = False
                    if job is None and job_id is not None:
                        terminal = reads.get_job(s, job_id=job_id).status in repo.TERMINAL_STATUSES
            except OperationalError:  # database restarting or unreachable: keep polling, never die
                log.warning("cannot reach the database; retrying in %.1f s", self.poll_seconds, exc_info=True)
                self._stop.wait(self.poll_seconds)
                continue
            if job is not None:
                results.append(self.run_claimed(job.id))
                released = False
                if once:
                    break
                continue
            if once or terminal:
                break
            if not released:  # idle now: give the workers back (e.g. Ray actors holding cluster CPUs)
                release = getattr(self.evaluator, "release", None)
                if release is not None:
                    release()
                released = True
            self._stop.wait(self.poll_seconds)
        return results

    def run_claimed(self, job_id: int) -> RunResult:
        """Run a job whose lease this runner holds, until it ends or must stop."""
        hb = Heartbeat(
            self.sessions,
            job_id=job_id,
            owner=self.owner,
            lease_seconds=self.lease_seconds,
            interval=self.heartbeat_seconds,
        )
        hb.start()
        ctx: JobContext | None = None
        try:
            with self.sessions() as s, repo.reading(s):
                job = reads.get_job(s, job_id=job_id)
                spec = job.job_spec
                # the config recorded at submission (simulation settings included) rebuilds the problem,
                # so a job keeps its settings when the code's defaults change between runs
                config = job.description.config or spec.problem_kwargs()
                problem = make_problem(spec.problem, **config)
                state = reads.load_latest_generation(s, job_id=job_id)
                keys, aF, aG = reads.load_archive_objectives(s, job_id=job_id)
            archive = Archive(keys, aF.reshape(len(keys), problem.n_obj), aG.reshape(len(keys), problem.n_constr))
            with self.sessions() as s, closing(ResultWriter(self.sessions.kw["bind"])) as rs:
                ctx = JobContext(
                    job_id=job_id, spec=spec, problem=problem, pspec=ProblemSpec(spec.problem, dict(config)),
                    session=s, writer=rs, archive=archive, heartbeat=hb, evaluator=self.evaluator, owner=self.owner,
                    lease_seconds=self.lease_seconds, stop_requested=self._stop, on_generation=self.on_generation,
                    sessions=self.sessions,
                )
                if spec.steady_batch is not None:
                    return (run_ahead if spec.ask_ahead else run_steady)(ctx, state)
                driver = Nsga2Driver.restore(spec, problem, state) if state else Nsga2Driver(spec, problem)
                try:
                    while True:
                        gen = driver.next_gen
                        if gen > spec.generations:
                            ctx.settle()
                            return ctx.complete()
                        # each commit runs behind the next generation's ask (run_generation settles it)
                        reason = run_generation(ctx, gen, driver, behind=True)
                        if reason is not None:
                            return ctx.halt(reason)
                finally:
                    ctx.settle()  # never leave a commit running past the run (e.g. when the ask raised)
        except repo.LeaseLost as exc:
            log.warning("job %s: %s", job_id, exc)
            return RunResult(job_id, "lost", _run(ctx))
        except OperationalError:  # the database went away: keep the job, its lease expires, resume later
            log.warning("job %s: database unreachable; leaving the job to be resumed", job_id, exc_info=True)
            return RunResult(job_id, "lost", _run(ctx))
        except EvaluatorUnavailable as exc:  # no workers (yet): not the job's fault, back to the queue
            log.warning("job %s: %s; back to the queue", job_id, exc)
            self._release_quietly(job_id)
            self._stop.wait(self.poll_seconds)
            return RunResult(job_id, "stopped", _run(ctx), error=str(exc))
        except Exception as exc:  # noqa: BLE001 - a broken job must not take the runner down
            err = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}"
            log.error("job %s failed: %s", job_id, err)
            self._release_quietly(job_id, status="failed", error=err)
            return RunResult(job_id, "failed", _run(ctx), error=err)
        finally:
            hb.stop()

    # ------------------------------------------------------------------------------------ internals

    def _release_quietly(self, job_id: int, *, status: str | None = None, error: str | None = None) -> None:
        """Release the lease (optionally with a final status); if even that fails, the lease expires."""
        try:
            with self.sessions() as s:
                repo.release_job(s, job_id=job_id, owner=self.owner, status=status, error=error)
        except Exception:  # never let cleanup kill the runner thread
            log.warning("job %s: could not release the lease; it will expire", job_id, exc_info=True)


def _run(ctx: JobContext | None) -> int:
    """Generations committed by a run that ended early (none if it ended before it began)."""
    return ctx.generations_run if ctx is not None else 0
