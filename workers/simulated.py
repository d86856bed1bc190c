"""A Ray evaluator whose evaluations take the time real rollouts take, for cluster-scale benchmarks.

The dispatch, streaming, retry and timeout code is the real `RayEvaluator`'s (this class only
changes what a "worker" is). A real worker is one Ray actor process per CPU; 1024 of them do not
fit in 24 GiB on one machine (≈ 150 MB each). Here a worker is a *slot*: a handful of async Ray
actors (`SlotHost`) each serve many slots, every slot running its evaluations one at a time (an
asyncio lock per slot) by sleeping for a duration drawn from rollouts measured for real
(`benchmarks/data/rollouts_*.json`). Seen from the coordinator this is what a real cluster does:
one object ref per evaluation, `tasks_per_worker` in flight per worker, results arriving when the
rollout would have finished, the same genome and result payloads over the wire. What it does not
reproduce: Ray's control plane for hundreds of separate actor processes, network latency between
machines, and CPU contention on the workers themselves.

With node dispatch (`node_dispatch=True`) a slot host is one simulated *node*: it gets the node's share
of the queued evaluations in one streaming call (`run_share`, as `workers.node_actor.NodeActor`) and
runs them on its slots (an asyncio semaphore of that many: at most one sleep per slot at a time, the
local pool of a real node), yielding what finished within `linger_s` of each other as one list. The
coordinator's side (`workers.node_dispatch`) is the real one.

Each result is a real measured record (duration, objectives, constraints, the real metrics
dictionary) chosen by a hash of the genome bytes: a pure function of the genome, so a retried
evaluation gives the same result and resumed runs stay bit-identical.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import socket
import time
from pathlib import Path
from typing import Any

import numpy as np
import ray

from workers.base import TaskResult
from workers.node_dispatch import NodePool
from workers.ray_actor import unpack_genome
from workers.ray_evaluator import RayEvaluator, _Worker


def load_records(path: str | Path, kinds: tuple[str, ...] = ("late",)) -> list[dict[str, Any]]:
    """Measured rollout records of the given kinds ('early': random genomes, 'late': near the seed)."""
    data = json.loads(Path(path).read_text())
    records = [r for r in data["records"] if r["kind"] in kinds]
    if not records:
        raise ValueError(f"{path}: no records of kind {kinds}")
    return records


def pick(records: list[dict[str, Any]], x: np.ndarray) -> dict[str, Any]:
    """The record a genome maps to: a pure function of its bytes."""
    digest = hashlib.blake2b(np.ascontiguousarray(x, dtype=np.float64).tobytes(), digest_size=8).digest()
    return records[int.from_bytes(digest, "little") % len(records)]


@ray.remote(num_cpus=0, max_restarts=0, max_task_retries=0)
class SlotHost:
    """Many simulated workers in one process: each slot evaluates one task at a time."""

    def __init__(self, records: list[dict[str, Any]], time_scale: float, host_index: int, slots: int = 1,
                 linger_s: float = 0.0) -> None:
        self.records = records
        self.slots, self.linger_s = slots, linger_s
        self.cancelled: set[int] = set()
        self.sem = asyncio.Semaphore(slots)  # the node's pool, shared by its calls (binds its loop at first use)
        self.time_scale = time_scale
        self.name = f"{socket.gethostname()}:{os.getpid()}"
        self.host_index = host_index
        self.locks: dict[int, asyncio.Lock] = {}
        # (start, end) of every simulated rollout, on the machine's monotonic clock (`perf_counter`,
        # the same in every process of one machine): when the workers were busy, seen from the workers
        self.spans: list[tuple[float, float]] = []
        # (time, count) of every arrival of work at this host, on the same clock: with the spans'
        # ends, how much work the host held at any moment (what the coordinator had sent it)
        self.arrivals: list[tuple[float, int]] = []

    async def take_spans(self) -> list[tuple[float, float]]:
        """The rollout spans recorded since the last call."""
        out, self.spans = self.spans, []
        return out

    async def take_arrivals(self) -> list[tuple[float, int]]:
        """The arrivals of work recorded since the last call."""
        out, self.arrivals = self.arrivals, []
        return out

    async def _sleep(self, dt: float) -> None:
        """One simulated rollout of `dt` seconds, recorded in `spans`."""
        t = time.perf_counter()
        await asyncio.sleep(dt)  # the rollout itself
        self.spans.append((t, time.perf_counter()))

    async def info(self, slot: int) -> dict[str, Any]:
        return {"pid": os.getpid(), "host": socket.gethostname(), "slot": slot, "sim_host": self.host_index}

    async def node_info(self) -> dict[str, Any]:
        return {"pid": os.getpid(), "host": socket.gethostname(), "node_id": str(self.host_index),
                "slots": self.slots, "pool_pids": []}

    def _one(self, index: int, x: np.ndarray | bytes) -> tuple[float, TaskResult]:
        rec = pick(self.records, unpack_genome(x))
        dt = float(rec["duration_s"]) * self.time_scale
        ev = {"objectives": rec["objectives"], "constraints": rec["constraints"], "metrics": rec["metrics"]}
        return dt, TaskResult(index, ev, None, dt, f"{self.name}/node")

    async def run_share(self, spec: Any, call: int, items: list[tuple[int, bytes]],
                        timeout_s: float | None = None) -> Any:
        """A node's share on its slots; yields lists of results (see the module docstring). The
        recorded durations are those of rollouts that finished, so `timeout_s` never fires here."""
        sem = self.sem
        self.arrivals.append((time.perf_counter(), len(items)))

        async def run(index: int, x: bytes) -> TaskResult:
            async with sem:
                dt, result = self._one(index, x)
                await self._sleep(dt)
                return result

        pending = {asyncio.ensure_future(run(i, x)) for i, x in items}
        try:
            while pending and call not in self.cancelled:
                done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
                if pending and self.linger_s > 0:
                    more, pending = await asyncio.wait(pending, timeout=self.linger_s)
                    done |= more
                yield [f.result() for f in done]
        finally:
            for f in pending:
                f.cancel()
            self.cancelled.discard(call)

    async def cancel(self, call: int) -> None:
        self.cancelled.add(call)

    async def evaluate(self, slot: int, spec: Any, index: int, x: np.ndarray | bytes) -> TaskResult:
        self.arrivals.append((time.perf_counter(), 1))
        lock = self.locks.setdefault(slot, asyncio.Lock())
        async with lock:  # one evaluation at a time per simulated worker, like a real actor
            rec = pick(self.records, unpack_genome(x))
            dt = float(rec["duration_s"]) * self.time_scale
            await self._sleep(dt)
            ev = {"objectives": rec["objectives"], "constraints": rec["constraints"], "metrics": rec["metrics"]}
            return TaskResult(index, ev, None, dt, f"{self.name}/{slot}")

    async def evaluate_many(
        self, slot: int, spec: Any, items: list[tuple[int, np.ndarray | bytes]]
    ) -> list[TaskResult]:
        self.arrivals.append((time.perf_counter(), len(items)))
        lock = self.locks.setdefault(slot, asyncio.Lock())
        out = []
        async with lock:  # the chunk's evaluations one after another, as `EvaluationActor.evaluate_many`
            for index, x in items:
                rec = pick(self.records, unpack_genome(x))
                dt = float(rec["duration_s"]) * self.time_scale
                await self._sleep(dt)
                ev = {"objectives": rec["objectives"], "constraints": rec["constraints"], "metrics": rec["metrics"]}
                out.append(TaskResult(index, ev, None, dt, f"{self.name}/{slot}"))
        return out


class _Call:
    def __init__(self, host: Any, method: str, slot: int) -> None:
        self.host, self.method, self.slot = host, method, slot

    def remote(self, *args: Any) -> Any:
        return getattr(self.host, self.method).remote(self.slot, *args)


class _SlotHandle:
    """Looks like an `EvaluationActor` handle to `RayEvaluator`: `.info`, `.evaluate`, `.evaluate_many`."""

    def __init__(self, host: Any, slot: int) -> None:
        self.host, self.slot = host, slot
        self.info = _Call(host, "info", slot)
        self.evaluate = _Call(host, "evaluate", slot)
        self.evaluate_many = _Call(host, "evaluate_many", slot)


class _SimNodePool(NodePool):
    """The simulated nodes: one slot host each, its share of the slots as its rollout pool."""

    ev: SimulatedRayEvaluator

    def targets(self) -> dict[str, int]:
        n, h = self.ev.n_slots, self.ev.n_hosts
        return {str(i): n // h + (i < n % h) for i in range(h)}

    def spawn(self, key: str, slots: int) -> Any:
        ref = self.ev._records_ref()
        return SlotHost.options(max_concurrency=100_000).remote(  # type: ignore[attr-defined]
            ref, self.ev.time_scale, int(key), slots, self.ev.linger_s)


class SimulatedRayEvaluator(RayEvaluator):
    """`RayEvaluator` over `workers` simulated slots spread across `hosts` async actors."""

    def __init__(
        self,
        records: list[dict[str, Any]],
        *,
        workers: int,
        hosts: int | None = None,
        time_scale: float = 1.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        if workers < 1:
            raise ValueError(f"workers must be at least 1, got {workers}")
        self.n_slots = workers
        self.n_hosts = min(workers, hosts or max(1, min(8, workers // 128)))
        self.records, self.time_scale = records, time_scale
        self._hosts: list[Any] = []
        self._next_slot = 0
        self._records: Any = None

    def _node_pool(self) -> NodePool:
        return _SimNodePool(self)

    def _records_ref(self) -> Any:
        if self._records is None:
            self._records = ray.put(self.records)
        return self._records

    def target_workers(self) -> int:
        return self.n_slots

    def _spawn(self) -> _Worker:
        if not self._hosts:
            ref = self._records_ref()
            self._hosts = [
                SlotHost.options(  # type: ignore[attr-defined]  # added by @ray.remote
                    max_concurrency=100_000
                ).remote(ref, self.time_scale, i)
                for i in range(self.n_hosts)
            ]
        slot = self._next_slot
        self._next_slot += 1
        handle = _SlotHandle(self._hosts[slot % self.n_hosts], slot)
        return _Worker(actor=handle, ready_ref=handle.info.remote())

    def _all_hosts(self) -> list[Any]:
        return list(self._hosts) + ([n.actor for n in self._nodes.nodes] if self._nodes is not None else [])

    def rollout_spans(self) -> list[tuple[float, float]]:
        """(start, end) of every simulated rollout so far, from every slot host (and empties them)."""
        return [span for spans in ray.get([h.take_spans.remote() for h in self._all_hosts()]) for span in spans]

    def rollout_arrivals(self) -> list[tuple[float, int]]:
        """(time, count) of every arrival of work at a slot host so far (and empties them)."""
        return [a for arrivals in ray.get([h.take_arrivals.remote() for h in self._all_hosts()]) for a in arrivals]

    def _drop(self, worker: _Worker) -> None:
        if worker in self._workers:  # a slot is dropped alone; its host lives on for the other slots
            self._workers.remove(worker)

    def release(self) -> None:
        self._workers.clear()

    def close(self) -> None:
        self._workers.clear()
        for h in self._hosts:
            try:
                ray.kill(h, no_restart=True)
            except Exception:  # noqa: BLE001 - already gone
                pass
        self._hosts = []
        super().close()
