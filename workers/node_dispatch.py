"""Node-level dispatch, the coordinator's side: one `NodeActor` per Ray node, each sent its share of
the queued evaluations in one streaming call (`RayEvaluator(node_dispatch=True)`).

The queue is shared over the nodes in proportion to their free rollout slots (the node's CPUs less
what it already holds), one call per node per dispatch; each call streams back lists of results.
Outcomes, attempts and retries are those of the per-evaluation actors (`RayEvaluator._settle`):
- a rollout that raises, a rollout process that dies or runs past `timeout_s` (the node kills it)
  comes back as that evaluation's error and costs it one attempt, so a genome that crashes the
  simulator is quarantined alone after `max_attempts`;
- a node actor that dies (SIGKILLed, its node lost) fails no evaluation by itself (its rollouts ran
  in its pool processes): every evaluation it still held goes back to the front of the queue with
  no attempt charged, to be sent to the nodes left; a replacement actor is started on that node if
  the node is still in the cluster.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import ray
from ray.exceptions import RayError
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from workers.base import EvalOutcome, EvalTask, ProblemSpec, TaskResult
from workers.node_actor import NodeActor
from workers.ray_actor import pack_genome, pack_spec

if TYPE_CHECKING:
    from workers.ray_evaluator import RayEvaluator, _Attempt

log = logging.getLogger(__name__)
_calls = itertools.count(1)  # call ids, unique in this process (a node actor serves several streams)


@dataclass(eq=False)
class _Node:
    key: str  # the Ray node id (a simulated host's index)
    actor: Any
    ready_ref: Any  # the pending node_info() call until the actor runs, then None
    info: dict[str, Any] = field(default_factory=dict)
    load: int = 0  # evaluations sent and not yet back
    spawned: float = field(default_factory=time.monotonic)
    replacement: bool = False  # started after a node actor of this pool died: work does not wait for it

    @property
    def ready(self) -> bool:
        return self.ready_ref is None

    @property
    def slots(self) -> int:
        return int(self.info.get("slots", 1))


@dataclass(eq=False)
class _Share:
    call: int
    node: _Node
    gen: Any  # the ObjectRefGenerator of the node's run_share
    items: dict[int, _Attempt]  # task index -> attempt, still outstanding


class NodePool:
    """The node actors of one evaluator: one per node of the cluster that has CPUs."""

    # How long a dispatch keeps the shares of node actors still starting (the first generation, a node
    # that joined) instead of handing everything to the nodes that started first.
    startup_grace_s = 10.0

    def __init__(self, ev: RayEvaluator) -> None:
        self.ev = ev
        self.nodes: list[_Node] = []
        self._startup_failures = 0
        self._lost = False

    def targets(self) -> dict[str, int]:
        """Node key -> rollout slots, for every node that should have an actor."""
        return {n["NodeID"]: int(n["Resources"].get("CPU", 0)) for n in ray.nodes()
                if n.get("Alive") and int(n.get("Resources", {}).get("CPU", 0)) > 0}

    def spawn(self, key: str, slots: int) -> Any:
        """A node actor owning `slots` CPUs of node `key`, pinned there."""
        return NodeActor.options(  # type: ignore[attr-defined]  # added by @ray.remote
            num_cpus=slots, max_concurrency=slots + 64,
            scheduling_strategy=NodeAffinitySchedulingStrategy(node_id=key, soft=False),
        ).remote(slots, self.ev.linger_s)

    def kill(self, node: _Node) -> None:
        try:
            ray.kill(node.actor, no_restart=True)
        except Exception:  # noqa: BLE001 - already dead is fine
            pass

    def drop(self, node: _Node) -> None:
        if node in self.nodes:
            self.nodes.remove(node)
        self.kill(node)

    def reconcile(self) -> None:
        """An actor for every node with CPUs; drop idle actors of nodes that left the cluster."""
        targets = self.targets()
        for n in [n for n in self.nodes if n.key not in targets and n.load == 0]:
            self.drop(n)
        have = {n.key for n in self.nodes}
        for key, slots in targets.items():
            if key not in have:
                actor = self.spawn(key, slots)
                self.nodes.append(_Node(key, actor, actor.node_info.remote(), info={"slots": slots},
                                        replacement=self._lost))

    def on_ready(self, node: _Node) -> None:
        from workers.ray_evaluator import NoWorkersError, _first_line

        try:
            node.info = ray.get(node.ready_ref)
            node.ready_ref = None
            self._startup_failures = 0
        except RayError as exc:
            self.drop(node)
            self._startup_failures += 1
            log.warning("node actor failed to start: %s", _first_line(exc))
            if self._startup_failures > 3 * max(1, len(self.targets())):
                raise NoWorkersError(f"node actors keep failing to start: {exc}") from exc

    def wait(self, timeout_s: float) -> list[dict[str, Any]]:
        self.reconcile()
        deadline = time.monotonic() + timeout_s
        while any(not n.ready for n in self.nodes) and time.monotonic() < deadline:
            starting = {n.ready_ref: n for n in self.nodes if not n.ready}
            done, _ = ray.wait(list(starting), num_returns=1, timeout=max(0.0, deadline - time.monotonic()))
            for ref in done:
                self.on_ready(starting[ref])
        running = [n for n in self.nodes if n.ready]
        try:  # fresh pool pids (a rollout process may have been replaced since the actor started)
            for n, info in zip(running, ray.get([n.actor.node_info.remote() for n in running]), strict=True):
                n.info = info
        except RayError:  # a node actor died meanwhile: the next evaluation notices and replaces it
            pass
        return self.infos()

    def infos(self) -> list[dict[str, Any]]:
        return [dict(n.info) for n in self.nodes if n.ready]

    def drop_all(self) -> None:
        for n in list(self.nodes):
            self.drop(n)


class NodeStream:
    """One open evaluation over a `NodePool`: `submit` any time, `next` the next outcome."""

    def __init__(self, ev: RayEvaluator, pool: NodePool, problem: ProblemSpec) -> None:
        self.ev, self.pool, self.problem = ev, pool, pack_spec(problem)
        self.queue: deque[_Attempt] = deque()
        self.shares: dict[Any, _Share] = {}  # generator -> share
        self.ready: deque[EvalOutcome] = deque()
        self.remaining = 0
        self._starved_since: float | None = None

    def submit(self, tasks: Sequence[EvalTask]) -> None:
        from workers.ray_evaluator import enqueue

        self.remaining += enqueue(tasks, self.queue, self.ready)
        self._dispatch()

    def _dispatch(self) -> None:
        """Share the queue over the node actors, most free slots first: one call per started node. The
        shares of node actors still starting (for at most `startup_grace_s`, replacements not at all)
        stay in the queue, so the first node to start does not get the whole generation."""
        now = time.monotonic()
        ready = [n for n in self.pool.nodes if n.ready]
        waiting = [n for n in self.pool.nodes if not n.ready and not n.replacement
                   and now - n.spawned < self.pool.startup_grace_s]
        if not self.queue or not ready:
            return
        nodes = ready + waiting
        heap = [(n.load - n.slots, i) for i, n in enumerate(nodes)]
        heapq.heapify(heap)
        shares: dict[int, list[_Attempt]] = {}
        held: list[_Attempt] = []
        while self.queue:
            load, i = heapq.heappop(heap)
            (shares.setdefault(i, []) if i < len(ready) else held).append(self.queue.popleft())
            heapq.heappush(heap, (load + 1, i))
        self.queue.extend(held)
        for i, items in shares.items():
            node, call = nodes[i], next(_calls)
            gen = node.actor.run_share.options(num_returns="streaming").remote(
                self.problem, call, [(a.task.index, pack_genome(a.task.x)) for a in items], self.ev.timeout_s)
            by_index = {a.task.index: a for a in items}
            assert len(by_index) == len(items), "a task index twice in one call"
            self.shares[gen] = _Share(call, node, gen, by_index)
            node.load += len(items)

    def _lose(self, node: _Node, exc: BaseException) -> None:
        """A node actor is gone: what it held goes back to the queue, no attempt charged."""
        from workers.ray_evaluator import _Attempt, _first_line

        log.warning("node actor died (%s:%s): %s", node.info.get("host", "?"), node.info.get("pid", "?"),
                    _first_line(exc))
        for gen, share in list(self.shares.items()):
            if share.node is node:
                del self.shares[gen]
                for a in reversed(list(share.items.values())):
                    self.queue.appendleft(_Attempt(a.task, a.attempt))
        node.load = 0
        self.pool.drop(node)
        self.pool._lost = True
        self.pool.reconcile()

    def _take(self, share: _Share, batch: list[TaskResult]) -> None:
        for result in batch:
            attempt = share.items.pop(result.index)
            share.node.load -= 1
            outcome = self.ev._settle(attempt, result, self.queue)
            if outcome is not None:
                self.ready.append(outcome)
        if not share.items:  # all back: the generator only has its end left, not worth a wake-up
            self.shares.pop(share.gen, None)

    def next(self) -> EvalOutcome:
        from workers.ray_evaluator import NoWorkersError

        if not self.remaining:
            raise RuntimeError("next() on a stream with nothing submitted")
        while not self.ready:
            self._dispatch()
            if self.shares:
                self._starved_since = None
            else:
                self._starved_since = self._starved_since or time.monotonic()
                if time.monotonic() - self._starved_since > self.ev.startup_timeout_s:
                    raise NoWorkersError(
                        f"no node actor could start for {self.ev.startup_timeout_s:g} s "
                        f"(cluster CPUs: {ray.cluster_resources().get('CPU', 0)})")
            starting = {n.ready_ref: n for n in self.pool.nodes if not n.ready}
            if not self.shares and not starting:
                time.sleep(0.5)
                self.pool.reconcile()
                continue
            refs = [*self.shares, *starting]
            done, rest = ray.wait(refs, num_returns=1, timeout=5.0)
            if done and rest:
                more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
                done += more
            items: list[tuple[_Share, Any]] = []
            for ref in done:
                if ref in starting:
                    self.pool.on_ready(starting[ref])
                    continue
                share = self.shares.get(ref)
                if share is None:  # its node was lost with an earlier one of this batch
                    continue
                try:
                    items.append((share, next(share.gen)))
                except StopIteration:  # ended with items outstanding: cannot happen unless cancelled
                    self._lose(share.node, RuntimeError("node call ended early"))
                except RayError as exc:
                    self._lose(share.node, exc)
            try:  # one round trip for every batch of this wake-up
                values = ray.get([r for _, r in items])
            except RayError:
                values = None
            for k, (share, ref) in enumerate(items):
                if share.gen not in self.shares:
                    continue
                try:
                    batch = values[k] if values is not None else ray.get(ref)
                except RayError as exc:
                    self._lose(share.node, exc)
                    continue
                self._take(share, batch)
        self.remaining -= 1
        return self.ready.popleft()

    def close(self) -> None:
        for share in self.shares.values():  # a consumer that stops early: the nodes drop what is queued
            try:
                share.node.actor.cancel.remote(share.call)
            except Exception:  # noqa: BLE001
                pass
            share.node.load -= len(share.items)
        self.shares.clear()
        self.queue.clear()
