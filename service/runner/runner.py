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
import time
import traceback
from collections.abc import Callable
from contextlib import closing
from dataclasses import dataclass

import numpy as np
from sqlalchemy.exc import OperationalError
from sqlalchemy.orm import Session, sessionmaker

from catgait_core.problems.base import Problem
from catgait_core.problems.registry import make_problem
from service.runner import telemetry
from service.runner.algorithm import Nsga2Driver
from service.runner.archive import Archive
from service.runner.writer import ResultWriter
from service.storage import repository as repo
from workers.base import EvalOutcome, EvalTask, Evaluator, EvaluatorUnavailable, ProblemSpec, failed_evaluation

log = logging.getLogger("catgait.runner")


def default_owner() -> str:
    """Lease owner name: unique per runner instance, readable in the jobs table."""
    return f"{socket.gethostname()}:{os.getpid()}:{secrets.token_hex(3)}"


class _Heartbeat(threading.Thread):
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
            except Exception:  # noqa: BLE001 - a DB hiccup is retried until the lease would expire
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
                        terminal = repo.get_job(s, job_id=job_id).status in repo.TERMINAL_STATUSES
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
        hb = _Heartbeat(
            self.sessions,
            job_id=job_id,
            owner=self.owner,
            lease_seconds=self.lease_seconds,
            interval=self.heartbeat_seconds,
        )
        hb.start()
        gens = 0
        steady_gens = [0]  # generations committed by the steady-state loop (it counts them itself)
        try:
            with self.sessions() as s:
                job = repo.get_job(s, job_id=job_id)
                spec = repo.job_spec(job)
                # the config recorded at submission (simulation settings included) rebuilds the problem,
                # so a job keeps its settings when the code's defaults change between runs
                config = (job.problem_description or {}).get("config") or spec.problem_kwargs()
                problem = make_problem(spec.problem, **config)
                state = repo.load_latest_generation(s, job_id=job_id)
                keys, aF, aG = repo.load_archive_objectives(s, job_id=job_id)
                s.rollback()
            driver = Nsga2Driver.restore(spec, problem, state) if state else Nsga2Driver(spec, problem)
            archive = Archive(keys, aF.reshape(len(keys), problem.n_obj), aG.reshape(len(keys), problem.n_constr))
            pspec = ProblemSpec(name=spec.problem, config=dict(config))
            with self.sessions() as s, closing(ResultWriter(self.sessions.kw["bind"])) as rs:
                if spec.steady_batch is not None:
                    from service.runner.steady import run_steady

                    return run_steady(self, s, rs, job_id, spec, problem, pspec, archive, hb, state, steady_gens)
                while True:
                    gen = driver.next_gen
                    if gen > spec.generations:
                        repo.release_job(s, job_id=job_id, owner=self.owner, status="completed")
                        return RunResult(job_id, "completed", gens)
                    status = repo.renew_lease(s, job_id=job_id, owner=self.owner, lease_seconds=self.lease_seconds)
                    reason = self._reason(hb, status)
                    if reason is not None:
                        return self._halt(s, job_id, reason, gens)
                    done = self._generation(
                        s,
                        rs,
                        job_id,
                        gen,
                        driver,
                        problem,
                        pspec,
                        archive,
                        hb,
                        spec.keep_every_k,
                        spec.effective_archive_size,
                    )
                    if done is not None:
                        return self._halt(s, job_id, done, gens)
                    gens += 1
                    if self.on_generation is not None:
                        self.on_generation(job_id, gen)
        except repo.LeaseLost as exc:
            log.warning("job %s: %s", job_id, exc)
            return RunResult(job_id, "lost", gens + steady_gens[0])
        except OperationalError:  # the database went away: keep the job, its lease expires, resume later
            log.warning("job %s: database unreachable; leaving the job to be resumed", job_id, exc_info=True)
            return RunResult(job_id, "lost", gens + steady_gens[0])
        except EvaluatorUnavailable as exc:  # no workers (yet): not the job's fault, back to the queue
            log.warning("job %s: %s; back to the queue", job_id, exc)
            self._release_quietly(job_id)
            self._stop.wait(self.poll_seconds)
            return RunResult(job_id, "stopped", gens + steady_gens[0], error=str(exc))
        except Exception as exc:  # noqa: BLE001 - a broken job must not take the runner down
            err = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=8)}"
            log.error("job %s failed: %s", job_id, err)
            self._release_quietly(job_id, status="failed", error=err)
            return RunResult(job_id, "failed", gens + steady_gens[0], error=err)
        finally:
            hb.stop()

    # ------------------------------------------------------------------------------------ internals

    def _release_quietly(self, job_id: int, **kwargs: object) -> None:
        """Release the lease (optionally with a final status); if even that fails, the lease expires."""
        try:
            with self.sessions() as s:
                repo.release_job(s, job_id=job_id, owner=self.owner, **kwargs)
        except Exception:  # noqa: BLE001 - never let cleanup kill the runner thread
            log.warning("job %s: could not release the lease; it will expire", job_id, exc_info=True)

    def _reason(self, hb: _Heartbeat, status: str | None | bool = False) -> str | None:
        """Why the runner must stop now (checked between evaluations), or None. `status` is the
        result of a direct lease renewal (None: not the owner any more), False when there was none."""
        if hb.lost.is_set() or status is None:
            return "lost"
        current = status if isinstance(status, str) else hb.status
        if current in ("paused", "cancelled"):
            return current
        if self._stop.is_set():
            return "stopped"
        return None

    def _halt(self, s: Session, job_id: int, reason: str, gens: int) -> RunResult:
        if reason != "lost":
            repo.release_job(s, job_id=job_id, owner=self.owner)
        return RunResult(job_id, reason, gens)

    def _generation(
        self,
        s: Session,
        rs: ResultWriter,
        job_id: int,
        gen: int,
        driver: Nsga2Driver,
        problem: Problem,
        pspec: ProblemSpec,
        archive: Archive,
        hb: _Heartbeat,
        keep_every_k: int,
        archive_size: int,
    ) -> str | None:
        """One generation; returns a stop reason if it had to stop before committing."""
        t0 = time.perf_counter()
        X = driver.ask()
        keep = gen == 1 or gen % keep_every_k == 0
        X = repo.store_offspring(s, job_id=job_id, owner=self.owner, gen=gen, x=X, keep_genomes=keep)
        driver.replace_offspring(X)
        results = repo.load_results(s, job_id=job_id, gen=gen)
        s.rollback()
        todo = [i for i in range(len(X)) if i not in results]
        eval_s = 0.0
        if todo:
            repo.mark_dispatched(s, job_id=job_id, gen=gen, indices=todo)
            outcomes = self.evaluator.evaluate(pspec, [EvalTask(index=i, x=X[i]) for i in todo])
            telemetry.set_inflight(len(todo))
            try:
                t = time.perf_counter()
                for outcome in outcomes:
                    eval_s += time.perf_counter() - t
                    results[outcome.index] = self._store(rs, job_id, gen, outcome, problem)
                    telemetry.set_inflight(len(X) - len(results))
                    if self._reason(hb) is not None:
                        break
                    t = time.perf_counter()
            finally:
                close = getattr(outcomes, "close", None)
                if close is not None:
                    close()
                telemetry.set_inflight(0)
                conflicts = rs.flush()  # every result is in the database before we go on or stop
            if conflicts:  # the first stored result wins
                log.warning(
                    "job %s gen %s: retries gave different results for %s; keeping the stored ones",
                    job_id,
                    gen,
                    [i for _, i in conflicts],
                )
                stored = repo.load_results(s, job_id=job_id, gen=gen)
                s.rollback()
                for _, i in conflicts:
                    results[i] = stored[i]
            if len(results) < len(X):
                return self._reason(hb) or "stopped"
        F = np.stack([results[i].f for i in range(len(X))])
        G = np.stack([results[i].g for i in range(len(X))]).reshape(len(X), problem.n_constr)
        driver.tell(F, G)
        state = driver.capture()
        failed = np.array([results[i].status == "failed" for i in range(len(X))])
        change = archive.update(gen=gen, X=X, F=F, G=G, cap=archive_size, failed=failed)
        with telemetry.commit_timer():
            repo.commit_generation(
                s,
                job_id=job_id,
                owner=self.owner,
                state=state,
                archive=change,
                wall_s=time.perf_counter() - t0,
                eval_s=eval_s,
            )
        return None

    def _store(
        self, rs: ResultWriter, job_id: int, gen: int, outcome: EvalOutcome, problem: Problem
    ) -> repo.StoredResult:
        """Queue one outcome for storing (failures as infeasible with their error); return it."""
        ev, error = outcome.evaluation, outcome.error
        if ev is not None:
            f = np.asarray(ev.objectives, dtype=np.float64).reshape(-1)
            g = np.asarray(ev.constraints, dtype=np.float64).reshape(-1)
            if f.shape != (problem.n_obj,) or g.shape != (problem.n_constr,):
                ev, error = None, f"evaluation returned shapes {f.shape}/{g.shape}"
            elif not (np.all(np.isfinite(f)) and np.all(np.isfinite(g))):
                ev, error = None, f"evaluation returned non-finite values: F={f.tolist()} G={g.tolist()}"
        failed = ev is None
        if failed:
            ev = failed_evaluation(problem.n_obj, problem.n_constr)
            metrics = {"failed": True}
        else:
            metrics = ev.to_dict()["metrics"]
        f = np.asarray(ev.objectives, dtype=np.float64)
        g = np.asarray(ev.constraints, dtype=np.float64)
        telemetry.result(problem=problem.name, worker=outcome.worker, failed=failed, duration_s=outcome.duration_s)
        rs.put(
            job_id=job_id,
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
        return repo.StoredResult(outcome.index, "failed" if failed else "done", f, g, error)
