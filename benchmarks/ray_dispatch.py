"""Driver CPU per result: one Ray actor call per evaluation against one streaming call per node.

When workers >= population every evaluation of a generation is its own actor call (chunking cannot
help: there are more call slots than evaluations). This measures what a node-level dispatch would
cost the coordinator instead: one call per node carrying that node's share of the generation, the
node running its share and streaming the results back (a Ray streaming generator) in batches of
whatever finished within `--linger` seconds. Evaluations are async sleeps of durations spread like
a generation's rollouts (uniform in [0, --max-s]) on `--nodes` async actors, so only the driver's
side is measured: process CPU of the driver per result, and the wall time of the whole set.

    .venv/bin/python benchmarks/ray_dispatch.py --evaluations 1000 --nodes 8 --linger 0.05
"""

from __future__ import annotations

import argparse
import asyncio
import shutil
import sys
import tempfile
import time
from typing import Any

import numpy as np
import ray


@ray.remote(num_cpus=0)
class Node:
    """Stands for one node's evaluations: each one sleeps for its duration."""

    def __init__(self, durations: list[float], linger: float) -> None:
        self.durations, self.linger = durations, linger

    async def _one(self, index: int, x: bytes) -> tuple[int, dict[str, Any], None, float, str]:
        d = self.durations[index % len(self.durations)]
        await asyncio.sleep(d)
        return index, {"objectives": [1.0, 2.0], "constraints": [0.0] * 4, "metrics": {"a": 1.0}}, None, d, "w"

    async def evaluate(self, spec: bytes, index: int, x: bytes) -> tuple[int, dict[str, Any], None, float, str]:
        return await self._one(index, x)

    async def evaluate_stream(self, spec: bytes, items: list[tuple[int, bytes]]) -> Any:
        pending = {asyncio.ensure_future(self._one(i, x)) for i, x in items}
        while pending:
            done, pending = await asyncio.wait(pending, return_when=asyncio.FIRST_COMPLETED)
            if pending and self.linger > 0:  # gather what finishes meanwhile: fewer, larger items
                more, pending = await asyncio.wait(pending, timeout=self.linger)
                done |= more
            yield [f.result() for f in done]


def per_evaluation(nodes: list[Any], n: int, spec: bytes, x: bytes) -> int:
    """As `RayEvaluator` at workers >= population: a call per evaluation, every finished ref per wake-up."""
    pending = [nodes[i % len(nodes)].evaluate.remote(spec, i, x) for i in range(n)]
    got = 0
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        if pending:
            more, pending = ray.wait(pending, num_returns=len(pending), timeout=0)
            done += more
        got += len(ray.get(done))
    return got


def per_node(nodes: list[Any], n: int, spec: bytes, x: bytes) -> int:
    """One streaming call per node with its share; results arrive as lists."""
    shares = [[(i, x) for i in range(h, n, len(nodes))] for h in range(len(nodes))]
    live = [node.evaluate_stream.options(num_returns="streaming").remote(spec, share)
            for node, share in zip(nodes, shares, strict=True)]
    got = 0
    while live:
        ready, _ = ray.wait(live, num_returns=1)
        for gen in ready:
            try:
                got += len(ray.get(next(gen)))
            except StopIteration:
                live.remove(gen)
    return got


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--evaluations", type=int, default=1000)
    ap.add_argument("--nodes", type=int, default=8)
    ap.add_argument("--max-s", type=float, default=1.2, help="durations uniform in [0, max-s]")
    ap.add_argument("--linger", type=float, default=0.05, help="seconds a node gathers results per item")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="rd_", dir="/tmp")
    ray.init(num_cpus=2, include_dashboard=False, _temp_dir=tmp, logging_level="ERROR")
    try:
        durations = list(np.random.default_rng(0).uniform(0.0, args.max_s, 997))
        nodes = [Node.options(max_concurrency=100_000).remote(durations, args.linger)  # type: ignore[attr-defined]
                 for _ in range(args.nodes)]
        ray.get([node.evaluate.remote(b"", 0, b"") for node in nodes])
        spec, x = b"s" * 200, np.zeros(43).tobytes()  # a fixed-speed call's argument sizes
        for _ in range(args.rounds):
            for name, run in (("per_evaluation", per_evaluation), ("per_node", per_node)):
                cpu, wall = time.process_time(), time.perf_counter()
                got = run(nodes, args.evaluations, spec, x)
                cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
                print(f"{name}: results={got} driver_cpu_us_per_result={cpu / got * 1e6:.0f} wall_s={wall:.2f}",
                      flush=True)
    finally:
        ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
