"""The node side of node-level dispatch: one Ray actor per node, running its share of a generation on a
local pool of rollout processes and streaming the results back in batches.

Why: with one actor call per evaluation the coordinator pays ≈ 0.7 ms of CPU per result (Ray's
submission path, one object ref to wait on and fetch), which at 1024 workers is most of its time.
A node actor takes its whole share in one call (a Ray streaming generator) and yields lists of the
results that finished within `linger_s` of each other, so the coordinator's Ray cost is per batch.

The pool: one spawned process per CPU the actor owns (`num_cpus` = the node's CPUs, pinned to its
node), each fed one evaluation at a time over a pipe by its own thread of the (threaded) actor. So the
actor knows which evaluation each process runs, and a process that dies (SIGKILL, simulator segfault)
or runs past `timeout_s` (then it is killed) fails exactly that evaluation, with error text, like a
per-evaluation actor would; the process is restarted and the pool goes on. A genome that kills its
process is therefore charged its own attempts and quarantined alone by the coordinator's retries.
A pool process exits by itself when the actor is gone (its parent changes), so killing a node actor
leaves no rollouts running.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import ray

from workers.base import TaskResult
from workers.ray_actor import unpack_genome, unpack_spec


def _serve(conn: Connection, parent: int) -> None:
    """A pool process: evaluate what arrives on `conn` until the pipe closes or the node actor dies."""
    from workers.local import run_task

    def watch() -> None:  # a SIGKILLed actor closes no pipe while we are inside a long rollout
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, daemon=True).start()
    conn.send(_READY)  # the rollout clock starts after this: a fresh process's start-up is not its rollout's
    while True:
        try:
            spec, index, x = conn.recv()
        except (EOFError, OSError):
            return
        conn.send(run_task(unpack_spec(spec), index, unpack_genome(x)))


_READY = "ready"
_START_LIMIT_S = 120.0  # a pool process that has not started by then is killed and replaced


@dataclass
class _Job:
    call: int
    index: int
    x: bytes


class _Proc:
    """One rollout process of the pool and the pipe to it."""

    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_serve, args=(child, os.getpid()), daemon=True)
        self.proc.start()
        child.close()
        self.started = False

    def wait_started(self, limit_s: float = _START_LIMIT_S) -> bool:
        """Wait for the process to say it is ready (once); False if it died or hung while starting."""
        deadline = time.monotonic() + limit_s
        while not self.started:
            if self.conn.poll(0.2):
                self.started = self.conn.recv() == _READY
            elif not self.proc.is_alive() or time.monotonic() > deadline:
                return False
        return True

    @property
    def pid(self) -> int:
        return int(self.proc.pid or 0)

    def kill(self) -> None:
        try:
            self.proc.kill()
            self.proc.join(5)
        except Exception:  # noqa: BLE001 - already gone
            pass
        self.conn.close()


@ray.remote(max_restarts=0, max_task_retries=0)
class NodeActor:
    """One per node: `run_share` streams batches of `TaskResult`s for the evaluations it was given."""

    def __init__(self, processes: int, linger_s: float) -> None:
        self.linger_s = linger_s
        self.ctx = mp.get_context("spawn")
        self.jobs: queue.Queue[_Job | None] = queue.Queue()
        self.results: dict[int, queue.Queue[TaskResult]] = {}
        self.cancelled: set[int] = set()
        self.spec: dict[int, bytes] = {}
        self.timeout_s: dict[int, float | None] = {}  # per call: the coordinator's setting when it sent it
        self.lock = threading.Lock()
        self.procs = [_Proc(self.ctx) for _ in range(max(1, processes))]
        self.threads = [threading.Thread(target=self._feed, args=(i,), daemon=True) for i in range(len(self.procs))]
        for t in self.threads:
            t.start()

    def node_info(self) -> dict[str, Any]:
        return {"pid": os.getpid(), "host": socket.gethostname(), "node_id": ray.get_runtime_context().get_node_id(),
                "slots": len(self.procs), "pool_pids": [p.pid for p in self.procs]}

    def _feed(self, slot: int) -> None:
        """Run queued evaluations on pool process `slot`, one at a time, restarting it when it dies."""
        while True:
            job = self.jobs.get()
            if job is None:
                return
            # what the call needs is taken now: a cancelled call's entries go while this slot works
            out, spec = self.results.get(job.call), self.spec.get(job.call)
            if out is None or spec is None or job.call in self.cancelled:
                continue
            out.put(self._run(slot, job, spec, self.timeout_s.get(job.call)))

    def _run(self, slot: int, job: _Job, spec: bytes, timeout_s: float | None) -> TaskResult:
        proc = self.procs[slot]
        name = f"{socket.gethostname()}:{proc.pid}"
        error, t0 = None, time.monotonic()
        try:
            if not proc.wait_started():
                raise EOFError("did not start")
            t0 = time.monotonic()
            proc.conn.send((spec, job.index, job.x))
            while True:
                if proc.conn.poll(0.2):
                    result = proc.conn.recv()
                    assert isinstance(result, TaskResult)
                    return result
                if not proc.proc.is_alive() and not proc.conn.poll(0):
                    error = f"rollout process died ({name}, exit code {proc.proc.exitcode})"
                    break
                if timeout_s is not None and time.monotonic() - t0 > timeout_s:
                    error = f"evaluation timed out after {timeout_s:g} s on {name}"
                    break
        except (EOFError, OSError) as exc:
            error = f"rollout process died ({name}): {type(exc).__name__}"
        proc.kill()  # dead or hung: a fresh process takes its place
        with self.lock:
            self.procs[slot] = _Proc(self.ctx)
        return TaskResult(job.index, None, error, time.monotonic() - t0, name)

    def run_share(self, spec: bytes, call: int, items: list[tuple[int, bytes]],
                  timeout_s: float | None) -> Iterator[list[TaskResult]]:
        """Evaluate `items` on the pool, each rollout killed past `timeout_s`; yield lists of results,
        each what finished within `linger_s`."""
        out: queue.Queue[TaskResult] = queue.Queue()
        self.spec[call], self.results[call], self.timeout_s[call] = spec, out, timeout_s
        try:
            for index, x in items:
                self.jobs.put(_Job(call, index, x))
            left = len(items)
            while left and call not in self.cancelled:
                batch = [out.get()]
                deadline = time.monotonic() + self.linger_s
                while len(batch) < left:
                    wait = deadline - time.monotonic()
                    try:
                        batch.append(out.get(timeout=wait) if wait > 0 else out.get_nowait())
                    except queue.Empty:
                        break
                if call in self.cancelled:
                    return
                left -= len(batch)
                yield batch
        finally:
            self.results.pop(call, None)
            self.spec.pop(call, None)
            self.timeout_s.pop(call, None)
            self.cancelled.discard(call)

    def cancel(self, call: int) -> None:
        """Drop the call's evaluations that have not started (a consumer that stops early)."""
        self.cancelled.add(call)
        out = self.results.get(call)
        if out is not None:  # wake its generator, which then ends
            out.put(TaskResult(-1, None, "cancelled", 0.0, ""))
