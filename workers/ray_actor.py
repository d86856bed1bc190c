"""The Ray side of an evaluation: the long-lived actor that runs rollouts (one process that keeps its
problems, and so their PyBullet clients, between evaluations) and the one-per-stream encoding of the
problem spec it is sent. `workers.ray_evaluator` drives a pool of them."""

from __future__ import annotations

import functools
import pickle
from typing import Any

import numpy as np
import ray

from workers.base import ProblemSpec, TaskResult
from workers.local import run_chunk, run_task


def pack_spec(spec: ProblemSpec) -> bytes:
    """A problem spec serialised once per stream: each actor call then carries plain bytes, which Ray
    sends without pickling anything (a cpg-gru spec holds a 2407-value initial genome)."""
    return pickle.dumps(spec, protocol=pickle.HIGHEST_PROTOCOL)


@functools.lru_cache(maxsize=16)
def unpack_spec(blob: bytes) -> ProblemSpec:
    """Inverse of `pack_spec` (only ever given bytes this package's coordinator packed), cached."""
    spec = pickle.loads(blob)
    if not isinstance(spec, ProblemSpec):
        raise TypeError(f"not a ProblemSpec: {type(spec).__name__}")
    return spec


def _spec(spec: ProblemSpec | bytes) -> ProblemSpec:
    return unpack_spec(spec) if isinstance(spec, bytes) else spec


def pack_genome(x: np.ndarray) -> bytes:
    """A genome as the raw little-endian float64 bytes each actor call carries: Ray sends bytes
    inline, while an ndarray argument goes through its pickle path (≈ 260 against ≈ 140 µs of driver
    CPU per call, measured over 1000 calls to an async actor)."""
    return np.ascontiguousarray(x, dtype="<f8").tobytes()


def unpack_genome(x: np.ndarray | bytes) -> np.ndarray:
    """Inverse of `pack_genome` (an array passes through): the very same float64 values."""
    if isinstance(x, bytes):
        return np.frombuffer(x, dtype="<f8").astype(np.float64)
    return x


@ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)
class EvaluationActor:
    """One worker process; its problems (and their PyBullet clients) live as long as it does."""

    def info(self) -> dict[str, Any]:
        import os
        import socket

        return {"pid": os.getpid(), "host": socket.gethostname(), "node_id": ray.get_runtime_context().get_node_id()}

    def evaluate(self, spec: ProblemSpec | bytes, index: int, x: np.ndarray | bytes) -> TaskResult:
        return run_task(_spec(spec), index, unpack_genome(x))

    def evaluate_many(
        self, spec: ProblemSpec | bytes, items: list[tuple[int, np.ndarray | bytes]]
    ) -> list[TaskResult]:
        """Several evaluations in one call, in order (one actor call's driver cost for all of them)."""
        return run_chunk(_spec(spec), [(index, unpack_genome(x)) for index, x in items])
