"""One-time work of a server process, done at startup instead of in a user's first request.

A fresh process's first `/history?max_points=1000` cost ≈ 25–50 ms more than a later cold read of
the same points (docs/scale.md, "A server process's one-time costs, paid at startup"), none of it
the job's data:

- FastAPI builds an included router's routes (dependencies, response models' validators and
  serializers) on the first request that walks that router;
- SQLAlchemy compiles each statement on its first execution per engine (then cached by shape);
- `np.unique` (the history's downsampling) imports `numpy.ma` on its first call.

`warm_up` pays these once, before the server accepts requests. It reads no job: the request walks the
routes to a 404, and the statements run for job id 0, which no job has (ids start at 1), so nothing of
any job is read or kept, and every response is what it was.
"""

from __future__ import annotations

import gc
import logging
import threading

import httpx
import numpy.ma  # noqa: F401 - imported by np.unique on first use; here at import time instead
from fastapi import FastAPI

from catgait_core.problems.registry import PROBLEM_NAMES
from service.api import catalogue
from service.storage import reads
from service.storage.errors import JobNotFound

log = logging.getLogger("catgait.api")

NO_JOB = 0  # job ids start at 1: the warm-up's reads match no row
UNROUTED = "/api/-warm-up-"  # a path no route owns: matching it walks every router


async def warm_up(app: FastAPI) -> None:
    """Build every router's routes and compile the history's statements (see the module docstring)."""
    try:
        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://warm-up") as client:
            await client.get(UNROUTED)
        with app.state.sessions() as session:
            try:
                reads.get_job(session, job_id=NO_JOB)
            except JobNotFound:
                pass
            reads.generation_counters(session, job_id=NO_JOB)
            reads.history_points(session, job_id=NO_JOB, gens=[1])
            reads.first_feasible_objectives(session, job_id=NO_JOB)
    except Exception:  # a warm-up that fails only leaves the first request slower
        log.warning("startup warm-up failed; the first requests pay it instead", exc_info=True)


def freeze_startup_heap() -> None:
    """Leave what the process has built by now (modules, routes, compiled statements: ≈ 130 k objects,
    all kept for the process's life) out of every later garbage collection. A full collection scans
    them all (70–200 ms on this machine) inside whichever request allocates past the collector's
    threshold, one of the first ones after startup; after `gc.freeze` it scans only what was made
    since. For a serving process only: objects frozen here that later become garbage in a cycle are
    never reclaimed (a test process making many apps would keep each one)."""
    gc.collect()
    gc.freeze()


def describe_problems(app: FastAPI) -> threading.Thread:
    """Build, on a thread, the catalogue entries of the problems the database's jobs use.

    A job page shows its problem's entry before anything else, and the first one of a server process
    built it in the request: for cpg-gru that imports PyTorch, ≈ 1.5–2 s. Started at startup and
    not waited for, the import runs while the server already answers; a request that needs the
    entry meanwhile waits for the import (Python's import lock), not for a second one. Only the
    problems some stored job names: a server of fixed-speed jobs never loads PyTorch for this."""

    def run() -> None:
        try:
            with app.state.sessions() as session:
                names = reads.job_problems(session)
            for name in names:
                if name in PROBLEM_NAMES:
                    catalogue.description(name)
        except Exception:  # only the first request of that problem is slower then
            log.warning("building the problems' catalogue entries at startup failed", exc_info=True)

    thread = threading.Thread(target=run, name="warm-up-problems", daemon=True)
    thread.start()
    return thread
