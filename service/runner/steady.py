"""Steady-state NSGA-II: keep `pop_size` evaluations in flight (or `steady_inflight`) and apply
results in batches as they arrive, so no worker waits for a generation's slowest rollout.

Why: with a barrier per generation, workers that drew short rollouts (early falls) idle until the
longest one of the generation ends; measured by `benchmarks/cluster_scale.py`, pop 100 on 64 workers
is busy ≈ 40 % of the time. Here a *step* replaces the generation (one `generations` row each):

1. ask `m` offspring from the current survivors (pymoo's own mating: tournament, SBX, PM, duplicate
   elimination, driven by the algorithm's PCG64), store them (row `k`, before any is evaluated) and
   submit them, topping the in-flight set up to `pop_size` (`steady_inflight`: more workers than the
   population stay busy, the offspring then bred from survivors more steps old);
2. take results as they finish until `steady_batch` of them are in, in arrival order, whatever step
   created them;
3. survival (pymoo's rank and crowding) over survivors ∪ batch, commit row `k` with the survivors,
   the RNG state, the batch applied (`applied`, in order) and the keys still in flight (`inflight`).

Generation 1 (the initial population) is evaluated with a barrier as in generational mode.

Resume is bit for bit: each commit is one transaction holding the survivors, the RNG state and the
exact keys of the batch it applied and of what is in flight, and every offspring's genome is stored
before it is evaluated and kept (retention notwithstanding) while it is in flight. A restarted runner
restores the last commit, reloads the in-flight genomes, takes their already stored results first (in
in-flight order) and evaluates the rest. The run is a pure function of the seed and of the recorded
application order; with the serial evaluator (results in submission order) a killed and resumed run
equals an uninterrupted one. `replay()` recomputes every step from the recorded order alone.
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from catgait_core.problems.base import Problem
from service import telemetry
from service.jobs.spec import JobSpec
from service.jobs.state import AlgorithmState
from service.runner.algorithm import Nsga2Driver
from service.runner.context import JobContext, RunResult
from service.runner.generation import run_generation
from service.runner.steady_driver import Key, SteadyDriver
from service.storage import generations as gen_store
from service.storage import reads
from service.storage import repository as repo
from workers.base import EvalTask
from workers.stream import open_stream

log = logging.getLogger("catgait.runner")


def bookkeeping(state: AlgorithmState) -> tuple[list[Key], list[Key]]:
    """(applied, inflight) keys recorded with a committed step (generation 1: none)."""
    book = state.rng_state.get("steady") or {}
    return [tuple(k) for k in book.get("applied", [])], [tuple(k) for k in book.get("inflight", [])]


def asked_ahead(state: AlgorithmState) -> int | None:
    """How many offspring of the step after this commit were asked before it (`ask_ahead`), None if
    that step is still to be asked (generation 1, or a job without `ask_ahead`)."""
    book = state.rng_state.get("steady") or {}
    return None if "ahead" not in book else int(book["ahead"])


def asked_count(spec: JobSpec, committed: int, inflight: int) -> int:
    """Offspring to ask after step `committed`: top the in-flight set up to `spec.in_flight`
    (pop_size unless `steady_inflight` says otherwise), but never ask for more than the remaining
    steps will apply."""
    assert spec.steady_batch is not None
    still_applied = (spec.generations - committed) * spec.steady_batch
    return max(0, min(spec.in_flight, still_applied) - inflight)


@dataclass
class _Pending:
    x: np.ndarray
    result: reads.StoredResult | None = None


def start_steady(
    ctx: JobContext, state: AlgorithmState | None
) -> tuple[SteadyDriver, AlgorithmState, dict[Key, _Pending]] | RunResult:
    """What both steady-state loops start from: the initial population (one generation with a
    barrier) unless resumed, the restored driver, and the offspring in flight in order, reloaded."""
    spec, problem, s = ctx.spec, ctx.problem, ctx.session
    if state is None:
        first = Nsga2Driver(spec, problem)
        reason = run_generation(ctx, 1, first)
        if reason is not None:
            return ctx.halt(reason)
        state = first.capture()
    driver = SteadyDriver.restore(spec, problem, state)
    _, inflight_keys = bookkeeping(state)
    with repo.reading(s):
        genomes = reads.load_offspring_genomes(s, job_id=ctx.job_id, keys=inflight_keys)
    return driver, state, {k: _Pending(genomes[k]) for k in inflight_keys}


class Flight:
    """What is out on the evaluator, for both steady-state loops: the evaluator sees tokens (one per
    submission, in order), the loops see keys (the step that created an offspring, its index)."""

    def __init__(self, ctx: JobContext) -> None:
        self.ctx = ctx
        self.stream = open_stream(ctx.evaluator, ctx.pspec)
        self.tokens: dict[int, Key] = {}  # EvalTask.index -> key, for what is submitted and not back yet
        self.submitted: set[Key] = set()
        self._next_token = 0

    def dispatch(self, pending: dict[Key, _Pending]) -> None:
        """Submit what has no result and is not out yet; its pending rows are created by the result
        writer, in queue order behind its offspring and before any of its results."""
        ctx = self.ctx
        todo = [k for k, p in pending.items() if p.result is None and k not in self.submitted]
        for g in sorted({g for g, _ in todo}):
            mark = functools.partial(gen_store.mark_dispatched, job_id=ctx.job_id, gen=g,
                                     indices=[i for gg, i in todo if gg == g])
            ctx.writer.call(mark, name=f"generation {g}'s pending rows")
        tasks = []
        for k in todo:
            self.tokens[self._next_token] = k
            self.submitted.add(k)
            tasks.append(EvalTask(index=self._next_token, x=pending[k].x))
            self._next_token += 1
        if tasks:
            self.stream.submit(tasks)
        telemetry.set_inflight(len(self.submitted))

    def take(self, pending: dict[Key, _Pending]) -> tuple[Key, float]:
        """Wait for the next outcome and hand it to the writer (its result set on `pending`); its key
        and the seconds spent waiting for it."""
        t = time.perf_counter()
        outcome = self.stream.next()
        waited = time.perf_counter() - t
        key = self.tokens.pop(outcome.index)
        self.submitted.discard(key)
        pending[key].result = self.ctx.store(key[0], replace(outcome, index=key[1]))
        telemetry.set_inflight(len(self.submitted))
        return key, waited

    def close(self) -> None:
        self.stream.close()
        telemetry.set_inflight(0)


def stored_first(ctx: JobContext, pending: dict[Key, _Pending]) -> list[Key]:
    """After a restart: the results stored before the kill, set on `pending`; their keys, in flight
    order, which is the order they are applied in."""
    with repo.reading(ctx.session):
        for g in sorted({g for g, _ in pending}):
            for i, res in reads.load_results(ctx.session, job_id=ctx.job_id, gen=g).items():
                if (g, i) in pending:
                    pending[(g, i)].result = res
    return [k for k, p in pending.items() if p.result is not None]


def run_steady(ctx: JobContext, state: AlgorithmState | None) -> RunResult:
    """The steady-state loop of a claimed job (see the module docstring)."""
    spec, problem, s, job_id = ctx.spec, ctx.problem, ctx.session, ctx.job_id
    assert spec.steady_batch is not None
    b = spec.steady_batch
    started = start_steady(ctx, state)
    if isinstance(started, RunResult):
        return started
    driver, state, pending = started
    arrived: list[Key] = []  # results in, not yet applied, in arrival order
    first_step = True
    flight = Flight(ctx)
    try:
        while True:
            committed = driver.next_gen - 1
            if committed >= spec.generations:
                return ctx.complete()
            reason = ctx.renew()
            if reason is not None:
                return ctx.halt(reason)
            t0 = time.perf_counter()
            gen = committed + 1
            X = driver.ask_step(asked_count(spec, committed, len(pending)))
            keep = gen % spec.keep_every_k == 0
            X = gen_store.store_offspring(s, job_id=job_id, owner=ctx.owner, gen=gen, x=X, keep_genomes=keep)
            driver.replace_offspring(X)
            for i, x in enumerate(X):
                pending[(gen, i)] = _Pending(x)
            if first_step:  # after a restart: results stored before the kill come first, in flight order
                first_step = False
                arrived = stored_first(ctx, pending)
            flight.dispatch(pending)
            eval_s = 0.0
            while len(arrived) < b:
                key, waited = flight.take(pending)
                eval_s += waited
                arrived.append(key)
                if ctx.reason() is not None:
                    ctx.writer.flush()
                    return ctx.halt(ctx.reason() or "stopped")
            for g, i in ctx.writer.flush():  # a retry brought a different result: the first stored one wins
                with repo.reading(s):
                    stored = reads.load_results(s, job_id=job_id, gen=g)
                pending[(g, i)].result = stored[i]
            batch, arrived = arrived[:b], arrived[b:]
            applied = [pending.pop(k) for k in batch]
            results = [p.result for p in applied if p.result is not None]
            assert len(results) == len(applied)  # every key of the batch has arrived
            keys = np.array(batch, dtype=np.int64).reshape(len(batch), 2)
            Xb = np.stack([p.x for p in applied])
            F = np.stack([r.f for r in results])
            G = np.stack([r.g for r in results]).reshape(len(batch), problem.n_constr)
            driver.tell_step(keys, Xb, F, G)
            ctx.commit(
                gen=gen,
                state=driver.capture_step(batch, list(pending)),
                X=Xb,
                F=F,
                G=G,
                failed=np.array([r.status == "failed" for r in results]),
                started=t0,
                eval_s=eval_s,
                new_keys=keys,
                keep_offspring_of={g for g, _ in pending},
            )
    finally:
        flight.close()


def replay(
    spec: JobSpec,
    problem: Problem,
    evaluate: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    applied: list[list[Key]] | None = None,
) -> list[AlgorithmState]:
    """Recompute a steady-state run in memory: no database, no evaluator, no clock.

    `applied[j]`: the keys step j + 2 applied, in order (as recorded in its commit). None: results
    arrive in submission order (what the serial evaluator does). Genomes are what the algorithm
    asks and `evaluate(x) -> (F, G)` scores them, so the run is a function of seed and order only.
    With `spec.ask_ahead` each step's offspring are asked one step early (see `ahead.py`): step k + 1
    from the survivors of step k - 1, submitted before tell k (behind what is in flight)."""
    assert spec.steady_batch is not None
    b = spec.steady_batch
    d = Nsga2Driver(spec, problem)
    X = d.ask()
    scores = [evaluate(x) for x in X]
    d.tell(np.array([f for f, _ in scores]), np.array([g for _, g in scores]).reshape(len(X), problem.n_constr))
    states = [d.capture()]
    driver = SteadyDriver.restore(spec, problem, states[0])
    flight: dict[Key, np.ndarray] = {}
    ahead: np.ndarray | None = None
    for j in range(spec.generations - 1):
        committed = driver.next_gen - 1
        if ahead is None:  # asked now (with `ask_ahead`, already in flight since the step before)
            Xs = driver.ask_step(asked_count(spec, committed, len(flight)))
            flight.update({(committed + 1, i): x for i, x in enumerate(Xs)})
        ahead = None
        if spec.ask_ahead and committed + 2 <= spec.generations:  # bred before this step's tell, and
            # in flight at once: a recorded batch may apply some of them
            ahead = driver.ask_step(asked_count(spec, committed + 1, len(flight) - b), gen=committed + 2)
            flight.update({(committed + 2, i): x for i, x in enumerate(ahead)})
        batch = list(flight)[:b] if applied is None else [tuple(k) for k in applied[j]]
        xs = [flight.pop(k) for k in batch]
        scores = [evaluate(x) for x in xs]
        driver.tell_step(
            np.array(batch, dtype=np.int64).reshape(len(batch), 2),
            np.stack(xs),
            np.array([f for f, _ in scores]),
            np.array([g for _, g in scores]).reshape(len(batch), problem.n_constr),
        )
        states.append(driver.capture())
    return states
