"""Steady-state NSGA-II with the ask one step ahead (`ask_ahead: 1`): each step's offspring are bred
and dispatched while the previous step's evaluations are in flight, so no worker waits for the
previous step's tell or its slowest rollout: the workers that finish step k's short rollouts (early
falls) take step k + 1's work, and the ask (pymoo's mating, 0.1–0.2 s of CPU at population 1000),
the tell and the commit all run while the cluster is busy.

Why a separate loop: in `steady.py` an ask follows its tell and is submitted at once, so the ask
can only run in that gap. Here step k + 1's offspring are asked from the survivors of step k - 1
(one step of lag in selection), which exist before step k's batch is in. On the job's one generator
the order of the draws is fixed, and with it the bits of every population:

    tell 1 (initial population), ask 2 from P1, ask 3 from P1, tell 2, ask 4 from P2, tell 3, ...

i.e. ask k + 1 follows tell k - 1 and precedes tell k. The counts are those of `steady_batch`'s
algorithm (`asked_count` of the in-flight set as it will stand after tell k), and results are
applied in arrival order as there, whichever step created them: step k's batch may hold results
of step k + 1 that came back before step k's slowest ones.

What resume needs is in commit k: the survivors P_k and the generator after tell k (before ask
k + 2), the batch applied, the keys in flight (step k + 1's among them), and `ahead`, the number of
step k + 1's offspring: those were asked and stored (row k + 1, pending) before commit k was
written, so a restarted runner restores commit k, reloads them (without the ones commit k
applied), submits them after what is in flight and asks step k + 2 again (checked against row
k + 2 when it was stored before the kill). `steady.replay()` recomputes a run.

In time, step k + 1 runs (on the runner thread but the commit and the writes): renew the lease,
start commit k on its own thread (`JobContext.commit(behind=True)`, which first waits until step
k + 1's offspring are stored), ask step k + 2 from the told algorithm, start its offspring's insert
on a thread of its own, queue its pending rows on the result writer and dispatch them behind what
is in flight, hand results to the writer until `steady_batch` are in, tell. The writer stores no
result of a step before its offspring row is committed; its rollouts may start before (a kill
then loses the row and the results together, and step k + 2 is asked again from commit k, which
does not count it). A step may also be dispatched before the previous commit is durable; after a
kill its results are found when its offspring are stored again (read with them and counted as
arrived at once, in index order), so none is evaluated twice.
"""

from __future__ import annotations

import functools
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from service.jobs.state import AlgorithmState
from service.runner.context import JobContext, RunResult
from service.runner.steady import (
    Flight,
    Key,
    SteadyDriver,
    _Pending,
    asked_ahead,
    asked_count,
    bookkeeping,
    start_steady,
    stored_first,
)
from service.runner.writer import Written
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo

log = logging.getLogger("catgait.runner")


@dataclass
class _Asked:
    """One step's offspring, stored, with the results a killed run already stored for them."""

    gen: int
    X: np.ndarray
    stored: dict[int, reads.StoredResult]
    dispatched: bool = False  # put in flight as soon as stored, before the previous step's tell
    written: Written | None = None  # the offspring's insert, when the result writer does it


def _ask_and_store(ctx: JobContext, driver: SteadyDriver, gen: int, m: int, stored_through: int) -> _Asked:
    """Ask step `gen`'s `m` offspring and store them. A step after `stored_through` (the newest row
    when the lease was taken) cannot have been stored: it is inserted on a thread of its own, ahead
    of any of its results (`ResultWriter.before`), and the runner goes on. An earlier one may have
    been (a run killed after storing it): the stored ones win, checked equal, and the results stored
    for them are read."""
    X = driver.ask_step(m, gen=gen)
    s, keep = ctx.session, gen % ctx.spec.keep_every_k == 0
    if gen > stored_through:
        store = functools.partial(_store_new, job_id=ctx.job_id, owner=ctx.owner, gen=gen, x=X, keep_genomes=keep)
        return _Asked(gen, X, {}, written=ctx.writer.before(gen, store, name=f"generation {gen}'s offspring"))
    X = gen_store.store_offspring(s, job_id=ctx.job_id, owner=ctx.owner, gen=gen, x=X, keep_genomes=keep)
    driver.replace_offspring(X)
    with repo.reading(s):
        stored = reads.load_results(s, job_id=ctx.job_id, gen=gen)
    return _Asked(gen, X, stored)


def _store_new(session: Session, *, job_id: int, owner: str, gen: int, x: np.ndarray, keep_genomes: bool) -> None:
    """Store offspring no earlier run stored. Another copy there means another runner took the job
    over since the lease was taken (and stored its own): this runner stops, as on a lost lease."""
    stored = gen_store.store_offspring(session, job_id=job_id, owner=owner, gen=gen, x=x, keep_genomes=keep_genomes)
    # `x` itself comes back when this insert stored it: only a copy found there is compared (19 MB)
    if stored is not x and stored.tobytes() != np.asarray(x, dtype=np.float64).tobytes():
        raise repo.LeaseLost(f"job {job_id}: generation {gen}'s offspring were stored by another runner")


def _reloaded(ctx: JobContext, gen: int, n: int) -> _Asked:
    """Step `gen`'s offspring as stored before the commit that recorded them as asked ahead."""
    with repo.reading(ctx.session):
        genomes = reads.load_offspring_genomes(ctx.session, job_id=ctx.job_id, keys=[(gen, i) for i in range(n)])
    X = np.stack([genomes[(gen, i)] for i in range(n)]) if n else np.empty((0, ctx.problem.n_var))
    return _Asked(gen, X, {})  # its stored results are read with the rest of the in-flight set


def run_ahead(ctx: JobContext, state: AlgorithmState | None) -> RunResult:
    """The steady-state loop with the ask one step ahead (see the module docstring)."""
    spec = ctx.spec
    assert spec.steady_batch is not None and spec.ask_ahead == 1
    b = spec.steady_batch
    started = start_steady(ctx, state)
    if isinstance(started, RunResult):
        return started
    driver, state, pending = started
    with repo.reading(ctx.session):
        stored_through = reads.last_stored_generation(ctx.session, job_id=ctx.job_id)
    n_ahead = asked_ahead(state)
    nxt = None if n_ahead is None else _reloaded(ctx, driver.next_gen, n_ahead)
    # keys of the step asked ahead that the restored commit applied already (dispatched ahead)
    applied_before: set[Key] = set(bookkeeping(state)[0])
    arrived: list[Key] = []  # results in, not yet applied, in arrival order
    first_step = True
    told: dict[str, Any] | None = None  # the last tell's commit, issued behind the next dispatch
    flight = Flight(ctx)

    def add(asked: _Asked) -> None:
        """Put a step's offspring in flight (after what is there); a stored result counts as arrived."""
        for i, x in enumerate(asked.X):
            k = (asked.gen, i)
            if k in pending or k in applied_before:
                continue
            pending[k] = _Pending(x, asked.stored.get(i))
            if pending[k].result is not None and not first_step:
                arrived.append(k)

    def stop(reason: str) -> RunResult:
        """End the run: the commit behind finishes first; a told step is committed unless the lease
        is gone (then its results are applied again by whoever resumes)."""
        ctx.settle()
        if told is not None and reason != "lost":
            ctx.commit(**told)
        return ctx.halt(reason)

    try:
        while True:
            committed = driver.next_gen - 1
            if committed >= spec.generations:
                if told is not None:
                    ctx.commit(**told)
                ctx.settle()
                return ctx.complete()
            ctx.settle()  # the commit behind, before the lease is renewed (it holds the job's row)
            reason = ctx.renew()
            if reason is not None:
                return stop(reason)
            t0 = time.perf_counter()
            gen = committed + 1
            if nxt is None:  # the first step after the initial population: nothing asked ahead yet
                nxt = _ask_and_store(ctx, driver, gen, asked_count(spec, committed, len(pending)), stored_through)
            assert nxt.gen == gen
            if not nxt.dispatched:  # first step or resumed: step gen's offspring go out now
                add(nxt)
            if first_step:  # after a restart: results stored before the kill come first, in flight order
                arrived = stored_first(ctx, pending)
                first_step = False
            flight.dispatch(pending)
            if told is not None:  # the previous step's commit, now that this step's work is out
                ctx.commit(**told, behind=True)
                told = None
            nxt = None
            if gen + 1 <= spec.generations:
                # step gen + 1, from the survivors before this step's tell, out as soon as it is stored:
                # the workers that finish this step's short rollouts take it instead of waiting
                m = asked_count(spec, gen, len(pending) - b)
                nxt = _ask_and_store(ctx, driver, gen + 1, m, stored_through)
                add(nxt)
                nxt.dispatched = True
                flight.dispatch(pending)
            eval_s = 0.0
            while len(arrived) < b:
                key, waited = flight.take(pending)
                eval_s += waited
                arrived.append(key)
                if ctx.reason() is not None:
                    ctx.writer.flush()
                    return stop(ctx.reason() or "stopped")
            told = _tell(ctx, driver, pending, arrived, b, gen, t0, eval_s, nxt)
            applied_before = set()
    finally:
        flight.close()
        ctx.settle()


def _tell(
    ctx: JobContext,
    driver: SteadyDriver,
    pending: dict[Key, _Pending],
    arrived: list[Key],
    b: int,
    gen: int,
    started: float,
    eval_s: float,
    nxt: _Asked | None,
) -> dict[str, Any]:
    """Apply the first `b` arrived results (taken off `pending` and `arrived`) and return the keyword
    arguments of their step's commit, which the caller issues after the next dispatch."""
    s, job_id = ctx.session, ctx.job_id
    for g, i in ctx.writer.flush():  # a retry brought a different result: the first stored one wins
        with repo.reading(s):
            stored = reads.load_results(s, job_id=job_id, gen=g)
        pending[(g, i)].result = stored[i]
    batch = arrived[:b]
    del arrived[:b]
    applied = [pending.pop(k) for k in batch]
    results = [p.result for p in applied if p.result is not None]
    assert len(results) == len(applied)  # every key of the batch has arrived
    keys = np.array(batch, dtype=np.int64).reshape(len(batch), 2)
    Xb = np.stack([p.x for p in applied])
    F = np.stack([r.f for r in results])
    G = np.stack([r.g for r in results]).reshape(len(batch), ctx.problem.n_constr)
    driver.tell_step(keys, Xb, F, G)
    return {
        "gen": gen,
        "state": driver.capture_step(batch, list(pending), None if nxt is None else len(nxt.X)),
        "X": Xb,
        "F": F,
        "G": G,
        "failed": np.array([r.status == "failed" for r in results]),
        "started": started,
        "eval_s": eval_s,
        "new_keys": keys,
        "keep_offspring_of": {g for g, _ in pending},
        "ended": time.perf_counter(),
        "after": None if nxt is None else nxt.written,  # the offspring it counts as asked ahead are stored
    }
