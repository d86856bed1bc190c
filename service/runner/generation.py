"""One generation with a barrier: ask -> store offspring -> evaluate what has no result -> store
each result -> tell -> commit. The generational loop runs it for every generation, the steady-state
loop for the initial population."""

from __future__ import annotations

import logging
import time

import numpy as np

from service import telemetry
from service.runner.algorithm import Nsga2Driver
from service.runner.context import JobContext
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from workers.base import EvalTask

log = logging.getLogger("catgait.runner")


def run_generation(ctx: JobContext, gen: int, driver: Nsga2Driver, behind: bool = False) -> str | None:
    """Generation `gen` of `ctx`'s job; returns a stop reason if it had to stop before committing.

    The previous generation's commit may still be running (`ctx.commit(behind=True)`): the ask needs
    only the algorithm in memory, so it overlaps that commit, which is settled before anything of this
    generation is written and before the lease is renewed (the renewal would wait for the commit's
    row lock on the job anyway). With `behind` this generation's commit is left running in turn."""
    s, job_id = ctx.session, ctx.job_id
    t0 = time.perf_counter()
    try:
        X = driver.ask()
    finally:
        ctx.settle()
    reason = ctx.renew()
    if reason is not None:
        return reason
    keep = gen == 1 or gen % ctx.spec.keep_every_k == 0
    X = gen_store.store_offspring(s, job_id=job_id, owner=ctx.owner, gen=gen, x=X, keep_genomes=keep)
    driver.replace_offspring(X)
    with repo.reading(s):
        results = reads.load_results(s, job_id=job_id, gen=gen)
    todo = [i for i in range(len(X)) if i not in results]
    eval_s = 0.0
    if todo:
        gen_store.mark_dispatched(s, job_id=job_id, gen=gen, indices=todo)
        outcomes = ctx.evaluator.evaluate(ctx.pspec, [EvalTask(index=i, x=X[i]) for i in todo])
        telemetry.set_inflight(len(todo))
        try:
            t = time.perf_counter()
            for outcome in outcomes:
                eval_s += time.perf_counter() - t
                results[outcome.index] = ctx.store(gen, outcome)
                telemetry.set_inflight(len(X) - len(results))
                if ctx.reason() is not None:
                    break
                t = time.perf_counter()
        finally:
            close = getattr(outcomes, "close", None)
            if close is not None:
                close()
            telemetry.set_inflight(0)
            conflicts = ctx.writer.flush()  # every result is in the database before we go on or stop
        if conflicts:  # the first stored result wins
            log.warning(
                "job %s gen %s: retries gave different results for %s; keeping the stored ones",
                job_id,
                gen,
                [i for _, i in conflicts],
            )
            with repo.reading(s):
                stored = reads.load_results(s, job_id=job_id, gen=gen)
            for _, i in conflicts:
                results[i] = stored[i]
        if len(results) < len(X):
            return ctx.reason() or "stopped"
    n_constr = ctx.problem.n_constr
    F = np.stack([results[i].f for i in range(len(X))])
    G = np.stack([results[i].g for i in range(len(X))]).reshape(len(X), n_constr)
    driver.tell(F, G)
    failed = np.array([results[i].status == "failed" for i in range(len(X))])
    ctx.commit(gen=gen, state=driver.capture(), X=X, F=F, G=G, failed=failed, started=t0, eval_s=eval_s,
               behind=behind)
    return None
