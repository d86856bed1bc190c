"""What one claimed job carries through its run: the per-job context shared by the generational
and the steady-state loop, the lease heartbeat, and the result of a run.

A generation needs the job's session, result writer, problem, archive and heartbeat; passing them
as one object keeps both loops (runner.py, steady.py) to the steps that differ, and puts the steps
they share (store an outcome, decide whether to stop, commit a generation) in one place.
"""

from __future__ import annotations

import functools
import logging
import math
import threading
import time
from collections.abc import Callable, Collection
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from catgait_core.problems.base import Problem, jsonable
from service import telemetry
from service.jobs.spec import JobSpec
from service.jobs.state import AlgorithmState
from service.runner.archive import Archive
from service.runner.writer import ResultWriter, Written
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from workers.base import EvalOutcome, Evaluator, ProblemSpec, failed_evaluation

log = logging.getLogger("catgait.runner")


class Heartbeat(threading.Thread):
    """Renews the lease every `interval` s with its own session; flags loss and the job's status."""

    def __init__(
        self, sessions: sessionmaker[Session], *, job_id: int, owner: str, lease_seconds: float, interval: float
    ) -> None:
        super().__init__(name=f"heartbeat-job-{job_id}", daemon=True)
        self.sessions, self.job_id, self.owner = sessions, job_id, owner
        self.lease_seconds, self.interval = lease_seconds, interval
        self.halt = threading.Event()
        self.lost = threading.Event()
        self.status: str = "running"
        self.renewals = 0

    def run(self) -> None:
        last_ok = time.monotonic()
        while not self.halt.wait(self.interval):
            try:
                with self.sessions() as s:
                    status = repo.renew_lease(s, job_id=self.job_id, owner=self.owner, lease_seconds=self.lease_seconds)
            except Exception:  # a DB hiccup is retried until the lease would expire
                log.warning("heartbeat for job %s failed", self.job_id, exc_info=True)
                if time.monotonic() - last_ok > self.lease_seconds:
                    self.lost.set()
                    return
                continue
            if status is None:
                self.lost.set()
                return
            self.status = status
            self.renewals += 1
            last_ok = time.monotonic()

    def stop(self) -> None:
        self.halt.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout=10)


@dataclass
class RunResult:
    job_id: int
    outcome: str  # completed | paused | cancelled | lost | stopped | failed
    generations_run: int
    error: str | None = None


@dataclass
class JobContext:
    """One claimed job while a runner works on it (one thread; not shared)."""

    job_id: int
    spec: JobSpec
    problem: Problem
    pspec: ProblemSpec  # what workers rebuild the problem from
    session: Session
    writer: ResultWriter
    archive: Archive
    heartbeat: Heartbeat
    evaluator: Evaluator
    owner: str
    lease_seconds: float
    stop_requested: threading.Event
    on_generation: Callable[[int, int], None] | None = None
    generations_run: int = 0  # committed by this run
    # opens the session a commit behind the next ask writes with (None: every commit in place)
    sessions: sessionmaker[Session] | None = None
    _behind: _CommitBehind | None = field(default=None, init=False, repr=False)

    # -------------------------------------------------------------------------------- stopping

    def reason(self, status: str | None | bool = False) -> str | None:
        """Why the runner must stop now (checked between evaluations), or None. `status` is the
        result of a direct lease renewal (None: not the owner any more), False when there was none."""
        if self.heartbeat.lost.is_set() or status is None:
            return "lost"
        current = status if isinstance(status, str) else self.heartbeat.status
        if current in ("paused", "cancelled"):
            return current
        if self.stop_requested.is_set():
            return "stopped"
        return None

    def renew(self) -> str | None:
        """Renew the lease directly before a generation; the reason to stop, if any."""
        status = repo.renew_lease(self.session, job_id=self.job_id, owner=self.owner, lease_seconds=self.lease_seconds)
        return self.reason(status)

    def halt(self, reason: str) -> RunResult:
        """Stop the run for `reason`: the lease goes back (unless it is already lost)."""
        if reason != "lost":
            repo.release_job(self.session, job_id=self.job_id, owner=self.owner)
        return RunResult(self.job_id, reason, self.generations_run)

    def complete(self) -> RunResult:
        repo.release_job(self.session, job_id=self.job_id, owner=self.owner, status="completed")
        return RunResult(self.job_id, "completed", self.generations_run)

    # ------------------------------------------------------------------------------- the steps

    def store(self, gen: int, outcome: EvalOutcome) -> reads.StoredResult:
        """Queue one outcome for storing (failures as infeasible with their error); return it."""
        problem = self.problem
        ev, error = outcome.evaluation, outcome.error
        if ev is not None:
            f = np.asarray(ev.objectives, dtype=np.float64).reshape(-1)
            g = np.asarray(ev.constraints, dtype=np.float64).reshape(-1)
            if f.shape != (problem.n_obj,) or g.shape != (problem.n_constr,):
                ev, error = None, f"evaluation returned shapes {f.shape}/{g.shape}"
            elif not all(map(math.isfinite, f.tolist() + g.tolist())):  # np.all: ~7 µs on two tiny arrays
                ev, error = None, f"evaluation returned non-finite values: F={f.tolist()} G={g.tolist()}"
        failed = ev is None
        if ev is None:
            ev = failed_evaluation(problem.n_obj, problem.n_constr)
            metrics: dict[str, Any] = {"failed": True}
        else:
            metrics = jsonable(ev.metrics)  # what `Evaluation.to_dict` gives as its metrics
        f = np.asarray(ev.objectives, dtype=np.float64)
        g = np.asarray(ev.constraints, dtype=np.float64)
        telemetry.result(problem=problem.name, worker=outcome.worker, failed=failed, duration_s=outcome.duration_s)
        self.writer.put(
            job_id=self.job_id,
            gen=gen,
            index=outcome.index,
            f=f,
            g=g,
            failed=failed,
            metrics=metrics,
            error=error,
            attempts=outcome.attempts,
            duration_s=outcome.duration_s,
            worker=outcome.worker,
        )
        return reads.StoredResult(outcome.index, "failed" if failed else "done", f, g, error)

    def commit(
        self,
        *,
        gen: int,
        state: AlgorithmState,
        X: np.ndarray,
        F: np.ndarray,
        G: np.ndarray,
        failed: np.ndarray,
        started: float,
        eval_s: float,
        new_keys: np.ndarray | None = None,
        keep_offspring_of: Collection[int] | None = None,
        behind: bool = False,
        ended: float | None = None,
        after: Written | None = None,
    ) -> None:
        """Update the archive with what was told and commit generation `gen` (one transaction).

        With `behind`, the transaction runs on its own session and thread while the caller goes on
        (asking the next generation's offspring, which needs only the told algorithm in memory), and
        `settle()` waits for it: the caller settles before its next write, so the database sees the
        same writes in the same order as with a commit in place. `ended`: when the generation's own
        work ended (`perf_counter`), for a commit issued later (`ask_ahead`); default now. `after`: a
        write queued on the result writer that this commit depends on (the offspring it counts as
        asked ahead), waited for before the transaction starts."""
        self.settle()
        change = self.archive.update(
            gen=gen, X=X, F=F, G=G, cap=self.spec.effective_archive_size, failed=failed, new_keys=new_keys
        )
        write = functools.partial(
            gen_store.commit_generation, job_id=self.job_id, owner=self.owner, state=state, archive=change,
            wall_s=(time.perf_counter() if ended is None else ended) - started, eval_s=eval_s,
            keep_offspring_of=keep_offspring_of,
        )
        if behind and self.sessions is not None:
            self._behind = _CommitBehind(self.sessions, gen, write, after)
            return
        if after is not None:
            after.wait()
        with telemetry.commit_timer():
            write(self.session)
        self._committed(gen)

    def settle(self) -> None:
        """Wait for a commit left running behind (`commit(behind=True)`); raise what it raised."""
        behind, self._behind = self._behind, None
        if behind is not None:
            self._committed(behind.wait())

    def _committed(self, gen: int) -> None:
        self.generations_run += 1
        if self.on_generation is not None:
            self.on_generation(self.job_id, gen)


class _CommitBehind(threading.Thread):
    """One generation's commit on its own session, while the runner thread asks the next offspring."""

    def __init__(self, sessions: sessionmaker[Session], gen: int, write: Callable[[Session], None],
                 after: Written | None = None) -> None:
        super().__init__(name=f"commit-gen-{gen}", daemon=True)
        self.sessions, self.gen, self.write, self.after = sessions, gen, write, after
        self.error: BaseException | None = None
        self.start()

    def run(self) -> None:
        try:
            if self.after is not None:
                self.after.wait()
            with self.sessions() as s, telemetry.commit_timer():
                self.write(s)
        except BaseException as exc:  # noqa: BLE001 - re-raised on the runner thread by wait()
            self.error = exc

    def wait(self) -> int:
        self.join()
        if self.error is not None:
            raise self.error
        return self.gen
