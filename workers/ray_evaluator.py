"""The Ray evaluator: rollouts on a pool of long-lived Ray actors, one per CPU of the cluster.

Why actors and not tasks: an actor is one process that keeps its problem, and so its PyBullet client,
between evaluations (the problem rebuilds a fresh world per rollout, so results stay bit-identical).
Each actor gets at most `tasks_per_worker` evaluations at a time (2: one running, one queued, so no
CPU idles while a result travels back), and results are streamed with `ray.wait(num_returns=1)`.

Faults are handled here, not by Ray's own retries, so that each evaluation's attempts are counted:
- an actor that dies (SIGKILLed process, simulator segfault, lost node) or runs past `timeout_s`
  (then it is killed) is dropped; the evaluation it was running counts one attempt, the ones queued
  behind it go back to the queue unchanged, and a replacement actor is started if the cluster
  still has the CPU for it;
- a rollout that raises comes back as error text (`run_task` never raises) and counts one attempt;
- after `max_attempts` attempts the task is yielded as failed with its error text: the runner
  records it as failed and infeasible, which quarantines a genome that crashes the simulator.
Only genomes (float64 vectors) and `Evaluation.to_dict()` results cross the wire; actors never
open the database. The actor pool follows the cluster's CPU count, checked at every `evaluate`.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import ray
from ray.exceptions import RayError, RayTaskError

from workers.base import EvalOutcome, EvalTask, EvaluatorUnavailable, ProblemSpec, TaskResult
from workers.cluster import RayConnection, connect_ray
from workers.local import batch_size_of
from workers.ray_actor import EvaluationActor, pack_genome, pack_spec

if TYPE_CHECKING:
    from workers.node_dispatch import NodePool, NodeStream

log = logging.getLogger(__name__)


class NoWorkersError(EvaluatorUnavailable):
    """The cluster offers no CPU on which an evaluation actor can start."""


@dataclass
class _Attempt:
    task: EvalTask
    attempt: int  # 1-based number of this try
    solo: bool = False  # its chunk's actor was lost: from now on it goes alone (see `_lose`)


@dataclass
class _Call:
    """One actor call: a chunk of evaluations (one unless `chunk_size` > 1) and its object ref."""

    items: list[_Attempt]
    ref: Any = None


@dataclass
class _Worker:
    actor: Any
    ready_ref: Any  # the pending info() call until the actor has started, then None
    info: dict[str, Any] = field(default_factory=dict)
    inflight: deque[_Call] = field(default_factory=deque)
    head_started: float = 0.0  # when the call at the head of `inflight` began (estimated)

    @property
    def ready(self) -> bool:
        return self.ready_ref is None

    @property
    def name(self) -> str:
        return f"{self.info.get('host', '?')}:{self.info.get('pid', '?')}" if self.info else "starting actor"


class RayEvaluator:
    """Evaluator seam over a Ray cluster; see the module docstring for dispatch and faults.

    `address`/`num_cpus`/`temp_dir` go to `connect_ray` when this process is not yet connected to
    Ray (then `close()` also disconnects); an existing connection is used as it is. `timeout_s`
    bounds one evaluation (None: unbounded); `startup_timeout_s` bounds how long a generation
    waits with no actor able to start before it raises `NoWorkersError`.

    `chunk_size` > 1 sends up to that many evaluations per actor call (`evaluate_many`, the results
    come back as one list): the coordinator's cost per actor call (argument pickling, Ray's
    submission path, one ref to wait on and fetch) is then shared by the chunk. A dispatch cuts
    the queue into equal chunks for the free worker slots (never more than `chunk_size`, never
    fewer than one), so once the queue runs short evaluations go one per call again and the
    generation's tail is not stretched. Outcomes, attempts and results are those of unchunked
    dispatch: a chunk's results are settled one by one, `timeout_s` applies per evaluation (a
    chunk may run `timeout_s` × its size), and when an actor dies under a chunk no attempt is
    charged to the chunk's evaluations, they are requeued to run alone, so a genome that crashes
    its worker is still the only one that uses up its attempts. A problem whose evaluations share
    work in a batch (`Problem.batch_size` > 1: cpg-gru's controller) is chunked up to that size even
    when `chunk_size` is 1, since there a chunk saves worker time as well as coordinator time.

    `node_dispatch` replaces the actor per CPU by one actor per node, sent its share of the queue in
    one streaming call and running it on a local pool of rollout processes; results come back in
    batches gathered over `linger_s` (see `workers.node_dispatch` for its faults). The coordinator's
    Ray cost is then per node call and per batch instead of per evaluation, which is what matters
    when there are more workers than evaluations and chunking cannot help.
    """

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        temp_dir: str | None = None,
        max_attempts: int = 3,
        timeout_s: float | None = 300.0,
        tasks_per_worker: int = 2,
        startup_timeout_s: float = 120.0,
        max_workers: int | None = None,
        chunk_size: int = 1,
        node_dispatch: bool = False,
        linger_s: float = 0.05,
    ) -> None:
        if max_attempts < 1:
            raise ValueError(f"max_attempts must be at least 1, got {max_attempts}")
        if timeout_s is not None and not timeout_s > 0:
            raise ValueError(f"timeout_s must be positive or None, got {timeout_s}")
        if tasks_per_worker < 1:
            raise ValueError(f"tasks_per_worker must be at least 1, got {tasks_per_worker}")
        if chunk_size < 1:
            raise ValueError(f"chunk_size must be at least 1, got {chunk_size}")
        if node_dispatch and chunk_size > 1:
            raise ValueError("chunk_size applies to per-actor dispatch, not to node_dispatch")
        if not linger_s >= 0:
            raise ValueError(f"linger_s must be at least 0, got {linger_s}")
        if max_workers is not None and max_workers < 1:
            raise ValueError(f"max_workers must be at least 1 or None, got {max_workers}")
        self.address, self.num_cpus, self.temp_dir = address, num_cpus, temp_dir
        self.max_attempts = max_attempts
        self.timeout_s = timeout_s
        self.tasks_per_worker = tasks_per_worker
        self.startup_timeout_s = startup_timeout_s
        self.max_workers = max_workers
        self.chunk_size = chunk_size
        self._connection: RayConnection | None = None
        self._workers: list[_Worker] = []
        self._startup_failures = 0
        self.linger_s = linger_s
        self._nodes: NodePool | None = self._node_pool() if node_dispatch else None

    @property
    def node_dispatch(self) -> bool:
        return self._nodes is not None

    def _node_pool(self) -> NodePool:
        from workers.node_dispatch import NodePool

        return NodePool(self)

    # -- pool management -------------------------------------------------------------------------

    def _connect(self) -> None:
        if not ray.is_initialized():
            self._connection = connect_ray(self.address, self.num_cpus, self.temp_dir)

    def target_workers(self) -> int:
        """One actor per CPU of the cluster (capped by `max_workers`)."""
        cpus = int(ray.cluster_resources().get("CPU", 0))
        return min(cpus, self.max_workers) if self.max_workers is not None else cpus

    def _spawn(self) -> _Worker:
        actor = EvaluationActor.remote()  # type: ignore[attr-defined]  # added by @ray.remote
        return _Worker(actor=actor, ready_ref=actor.info.remote())

    def _reconcile(self) -> None:
        """Grow the pool to the cluster's CPU count; drop actors that cannot start any more, and actors
        whose node has left the cluster (one that got no work since its node died would otherwise be
        listed, and sent work, as if alive)."""
        alive = {n["NodeID"] for n in ray.nodes() if n.get("Alive")}
        lost = [w for w in self._workers
                if w.ready and not w.inflight and "node_id" in w.info and w.info["node_id"] not in alive]
        for w in lost:
            self._drop(w)
        target = self.target_workers()
        surplus = len(self._workers) - target
        for w in [w for w in self._workers if not w.ready][: max(surplus, 0)]:
            self._drop(w)
        while len(self._workers) < target:
            self._workers.append(self._spawn())

    def _drop(self, worker: _Worker) -> None:
        if worker in self._workers:
            self._workers.remove(worker)
        try:
            ray.kill(worker.actor, no_restart=True)
        except Exception:  # noqa: BLE001 - already dead is fine
            pass

    def workers(self) -> list[dict[str, Any]]:
        """The started actors: pid, host and Ray node id of each (for status pages and tests); with
        node dispatch, the node actors (their rollout slots and pool process pids too)."""
        if self._nodes is not None:
            return self._nodes.infos()
        return [dict(w.info) for w in self._workers if w.ready]

    def wait_for_workers(self, timeout_s: float = 60.0) -> list[dict[str, Any]]:
        """Start the pool now (instead of at the first evaluation) and wait until every actor runs."""
        self._connect()
        if self._nodes is not None:
            return self._nodes.wait(timeout_s)
        self._reconcile()
        deadline = time.monotonic() + timeout_s
        while any(not w.ready for w in self._workers) and time.monotonic() < deadline:
            refs = [w.ready_ref for w in self._workers if not w.ready]
            done, _ = ray.wait(refs, num_returns=1, timeout=max(0.0, deadline - time.monotonic()))
            for ref in done:
                self._on_ready(next(w for w in self._workers if w.ready_ref == ref))
        return self.workers()

    def _on_ready(self, worker: _Worker) -> None:
        try:
            worker.info = ray.get(worker.ready_ref)
            worker.ready_ref = None
            self._startup_failures = 0
        except RayError as exc:
            self._drop(worker)
            self._startup_failures += 1
            log.warning("evaluation actor failed to start: %s", _first_line(exc))
            if self._startup_failures > 3 * max(1, self.target_workers()):
                raise NoWorkersError(f"evaluation actors keep failing to start: {exc}") from exc

    # -- evaluation ------------------------------------------------------------------------------

    def evaluate(self, problem: ProblemSpec, tasks: Sequence[EvalTask]) -> Iterator[EvalOutcome]:
        """Yield one outcome per task as each finishes (see the module docstring for retries)."""
        stream = self.stream(problem)
        try:
            stream.submit(tasks)
            while stream.remaining:
                yield stream.next()
        finally:
            stream.close()

    def stream(self, problem: ProblemSpec) -> RayStream | NodeStream:
        """An open-ended stream (`workers.stream`): tasks may be submitted while others run."""
        self._connect()
        if self._nodes is not None:
            from workers.node_dispatch import NodeStream

            self._nodes.reconcile()
            return NodeStream(self, self._nodes, problem)
        self._reconcile()
        return RayStream(self, problem)

    def _collect(
        self, ref: Any, queue: deque[_Attempt], owner: dict[Any, _Worker], fetched: dict[Any, Any] | None = None
    ) -> list[EvalOutcome]:
        """Take one finished actor call (its value from `fetched` when already there); the outcomes of
        its tasks that are done for good."""
        worker = owner.pop(ref)
        call = next(c for c in worker.inflight if c.ref == ref)
        try:
            value = fetched[ref] if fetched is not None and ref in fetched else ray.get(ref)
            results = value if len(call.items) > 1 else [value]
        except RayTaskError as exc:  # the actor method itself raised (run_task never does on its own)
            err = f"{type(exc).__name__}: {exc}"
            results = [TaskResult(a.task.index, None, err, 0.0, worker.name) for a in call.items]
        except RayError as exc:  # the actor is gone: process killed, node lost, ...
            lost = self._lose(worker, f"worker process died ({worker.name}): {_first_line(exc)}", queue, owner)
            return [] if lost is None else [lost]
        worker.inflight.remove(call)
        worker.head_started = time.monotonic()
        out = [self._settle(a, r, queue) for a, r in zip(call.items, results, strict=True)]
        return [o for o in out if o is not None]

    @staticmethod
    def _chunk(queue: deque[_Attempt], free_slots: int, cap: int) -> int:
        """Evaluations per call for this dispatch: the queue shared equally over the free call slots,
        at most `cap` (so a short queue, the end of a generation, goes one per call)."""
        if cap == 1 or free_slots < 1:
            return 1
        return max(1, min(cap, -(-len(queue) // free_slots)))

    def _dispatch(self, problem: Any, queue: deque[_Attempt], owner: dict[Any, _Worker], cap: int = 1) -> None:
        """Top every started actor up to `tasks_per_worker` calls, least loaded first (in pool order
        among equals): one pass per load level, so a dispatch costs O(workers), not per task."""
        if not queue:
            return
        ready = [w for w in self._workers if w.ready]
        size = self._chunk(queue, sum(max(0, self.tasks_per_worker - len(w.inflight)) for w in ready), cap)
        for level in range(self.tasks_per_worker):
            for worker in ready:
                if not queue:
                    return
                if len(worker.inflight) != level:
                    continue
                items = [queue.popleft()]
                while len(items) < size and queue and not items[0].solo and not queue[0].solo:
                    items.append(queue.popleft())
                call = _Call(items)
                if len(items) == 1:
                    call.ref = worker.actor.evaluate.remote(problem, items[0].task.index, pack_genome(items[0].task.x))
                else:
                    call.ref = worker.actor.evaluate_many.remote(
                        problem, [(a.task.index, pack_genome(a.task.x)) for a in items]
                    )
                if not worker.inflight:
                    worker.head_started = time.monotonic()
                worker.inflight.append(call)
                owner[call.ref] = worker

    def _settle(self, item: _Attempt, result: TaskResult, queue: deque[_Attempt]) -> EvalOutcome | None:
        """An outcome when the task is finished (success or attempts used up), else requeue it."""
        err = result.error
        if err is not None and item.attempt < self.max_attempts:
            log.info("evaluation %d failed (attempt %d/%d): %s", result.index, item.attempt, self.max_attempts, err)
            queue.appendleft(_Attempt(item.task, item.attempt + 1))
            return None
        if err is not None:
            err = f"failed after {item.attempt} attempt(s): {err}"
        return result.outcome(item.attempt, error=err)

    def _lose(
        self, worker: _Worker, error: str, queue: deque[_Attempt], owner: dict[Any, _Worker]
    ) -> EvalOutcome | None:
        """Drop a dead or hung actor: its running evaluation costs one attempt, the rest are requeued.
        A running chunk of several costs none (which of them killed the actor is unknown): they are
        requeued to run alone, where a culprit then uses up its own attempts.

        Returns the failed outcome of the running evaluation if that was its last attempt.
        """
        log.warning("%s", error)
        calls = list(worker.inflight)
        worker.inflight.clear()
        for c in calls:
            owner.pop(c.ref, None)
        self._drop(worker)
        for c in reversed(calls[1:]):
            for a in reversed(c.items):
                queue.appendleft(_Attempt(a.task, a.attempt, a.solo))
        if calls and len(calls[0].items) > 1:
            for a in reversed(calls[0].items):
                queue.appendleft(_Attempt(a.task, a.attempt, solo=True))
            calls = []
        self._reconcile()
        if not calls:
            return None
        head = calls[0].items[0]
        return self._settle(head, TaskResult(head.task.index, None, error, 0.0, worker.name), queue)

    def _expire(self, queue: deque[_Attempt], owner: dict[Any, _Worker]) -> list[EvalOutcome]:
        """Kill every actor whose running evaluation is past `timeout_s`; return the tasks that failed for good."""
        if self.timeout_s is None:
            return []
        now = time.monotonic()
        failed = []
        for w in [w for w in self._workers if w.inflight and now - w.head_started > self._deadline(w)]:
            outcome = self._lose(w, f"evaluation timed out after {self.timeout_s:g} s on {w.name}", queue, owner)
            if outcome is not None:
                failed.append(outcome)
        return failed

    def _deadline(self, worker: _Worker) -> float:
        """Seconds the call at the head of `worker.inflight` may run: `timeout_s` per evaluation."""
        assert self.timeout_s is not None
        return self.timeout_s * len(worker.inflight[0].items)

    def _wait_timeout(self) -> float:
        waits = [5.0]
        if self.timeout_s is not None:
            now = time.monotonic()
            waits += [w.head_started + self._deadline(w) - now for w in self._workers if w.inflight]
        return max(0.01, min(waits))

    def release(self) -> None:
        """Kill the actors but stay connected: an idle coordinator must not hold the cluster's CPUs
        (another coordinator on the same cluster would starve). The next `evaluate` starts them again."""
        for w in list(self._workers):
            self._drop(w)
        if self._nodes is not None:
            self._nodes.drop_all()

    def close(self) -> None:
        """Kill the actors; disconnect from Ray if this evaluator connected."""
        for w in list(self._workers):
            self._drop(w)
        if self._nodes is not None:
            self._nodes.drop_all()
        if self._connection is not None:
            self._connection.close()
            self._connection = None

    def __enter__(self) -> RayEvaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RayStream:
    """One open evaluation on a `RayEvaluator`'s actors: `submit` any time, `next` the next outcome."""

    def __init__(self, ev: RayEvaluator, problem: ProblemSpec) -> None:
        self.ev, self.problem = ev, pack_spec(problem)
        # at most this many evaluations per call: the evaluator's chunk size, or more for a problem
        # whose evaluations share work in a batch (cpg-gru's controller), where chunks save rollout time
        self.chunk = max(ev.chunk_size, batch_size_of(problem))
        self.queue: deque[_Attempt] = deque()
        self.owner: dict[Any, _Worker] = {}  # in-flight ref -> worker
        self.ready: deque[EvalOutcome] = deque()
        self.remaining = 0  # submitted and not yet returned by next()
        self._starved_since: float | None = None  # since when nothing has been in flight

    def submit(self, tasks: Sequence[EvalTask]) -> None:
        self.remaining += enqueue(tasks, self.queue, self.ready)
        self.ev._dispatch(self.problem, self.queue, self.owner, self.chunk)

    def next(self) -> EvalOutcome:
        ev, queue, owner = self.ev, self.queue, self.owner
        if not self.remaining:
            raise RuntimeError("next() on a stream with nothing submitted")
        while not self.ready:
            ev._dispatch(self.problem, queue, owner, self.chunk)
            if owner:
                self._starved_since = None
            else:
                self._starved_since = self._starved_since or time.monotonic()
                if time.monotonic() - self._starved_since > ev.startup_timeout_s:
                    raise NoWorkersError(
                        f"no evaluation actor could start for {ev.startup_timeout_s:g} s "
                        f"(cluster CPUs: {ray.cluster_resources().get('CPU', 0)})"
                    )
            starting = {w.ready_ref: w for w in ev._workers if not w.ready}
            if not owner and not starting:  # no actor at all: wait for the cluster to offer a CPU
                time.sleep(0.5)
                ev._reconcile()
                continue
            refs = [*owner, *starting]
            done, rest = ray.wait(refs, num_returns=1, timeout=ev._wait_timeout())
            if done and rest:  # take everything else that has finished too: one pass over the refs per
                more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)  # wake-up, not per result
                done += more
            finished = [r for r in done if r not in starting]
            try:  # one round trip for all of them; a dead actor's ref makes _collect fetch one by one
                fetched: dict[Any, Any] | None = dict(zip(finished, ray.get(finished), strict=True))
            except RayError:
                fetched = None
            for ref in done:
                if ref in starting:
                    ev._on_ready(starting[ref])
                    continue
                if ref not in owner:  # its actor died with an earlier ref of this batch: requeued
                    continue
                self.ready.extend(ev._collect(ref, queue, owner, fetched))
            self.ready.extend(ev._expire(queue, owner))
        self.remaining -= 1
        return self.ready.popleft()

    def close(self) -> None:
        for ref in self.owner:  # a consumer that stops early: drop what is still queued on the actors
            try:
                ray.cancel(ref)
            except Exception:  # noqa: BLE001
                pass
        for w in self.ev._workers:
            w.inflight.clear()
        self.owner.clear()
        self.queue.clear()


def enqueue(tasks: Sequence[EvalTask], queue: deque[_Attempt], ready: deque[EvalOutcome]) -> int:
    """Queue each task's first attempt, its genome as contiguous float64; a genome that is no array
    of numbers fails at once (no attempt). Returns how many tasks were taken."""
    for task in tasks:
        try:
            x = np.ascontiguousarray(task.x, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            ready.append(EvalOutcome(index=task.index, evaluation=None, error=f"GenomeError: {exc}", attempts=0))
            continue
        queue.append(_Attempt(EvalTask(task.index, x), 1))
    return len(tasks)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}"


__all__ = ["EvaluationActor", "NoWorkersError", "RayEvaluator", "RayStream"]
