"""The result writer: stores each evaluation result the moment it arrives, on its own thread.

With a serial evaluator every database round trip would otherwise stall the next evaluation (on a
busy PostgreSQL a round trip is 1-3 ms). The writer takes results from a queue in arrival order and
writes them with one conditional UPDATE each on a dedicated autocommit connection, while the runner
goes on evaluating; results that queue up while a write is in progress (hundreds of workers) go
together as one executemany (one round trip), so the writer keeps up at thousands of results/s.
`flush()` is the barrier: the runner calls it before `tell`, before stopping, and it reports the
results that the database refused because a different one was stored first.

The steady-state loops also hand it the writes those results depend on. A step's pending
evaluation rows go in the queue (`call`: in queue order, each in its own transaction on a session
of its own). A step's offspring (19 MB for 1000 genomes of 2407 genes) are inserted on a thread of
their own (`before`) while the runner goes on and the writer stores other steps' results; the
writer stores no result of that step until the insert is committed, so no result is ever stored
before the offspring it belongs to. Whoever else needs such a write durable (the commit that counts
those offspring as asked) waits for its `Written`.

A SIGKILL can lose only what is not yet written (normally nothing, at most the last results and
the writes queued with them); lost results are evaluated again after the restart, which the
at-least-once contract allows, and lost offspring are asked again from the last commit, which
recorded none of them.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from service.storage import generations as gen_store

log = logging.getLogger("catgait.runner")


class Written:
    """A write that results depend on (`write(session)`, one transaction on a session of its own):
    `wait()` returns once it is committed, or raises what it (or, queued, an earlier write) raised."""

    def __init__(self, write: Callable[[Session], None], name: str) -> None:
        self.write, self.name = write, name
        self._done = threading.Event()
        self._error: BaseException | None = None

    def run_on(self, engine: Engine) -> BaseException | None:
        """Do the write (on the calling thread); what it raised, if anything."""
        try:
            with Session(engine, expire_on_commit=False) as own:
                self.write(own)
        except BaseException as exc:  # raised again by wait(), on the waiter's thread
            log.error("%s failed", self.name, exc_info=True)
            self.finish(exc)
            return exc
        self.finish(None)
        return None

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def finish(self, error: BaseException | None) -> None:
        self._error = error
        self._done.set()

    def wait(self, timeout: float | None = None) -> None:
        if not self._done.wait(timeout):
            raise TimeoutError(f"{self.name} not written after {timeout} s")
        if self._error is not None:
            raise self._error


class ResultWriter(threading.Thread):
    """Single-consumer queue of `gen_store.store_evaluation` keyword arguments, and of the writes
    (`call`) their rows depend on, applied in queue order."""

    def __init__(self, engine: Engine, *, name: str = "result-writer", max_batch: int = 500) -> None:
        super().__init__(name=name, daemon=True)
        self.engine = engine
        self.max_batch = max_batch
        self._queue: queue.Queue[dict[str, Any] | Written | None] = queue.Queue()
        self._conflicts: list[tuple[int, int]] = []
        self._before: dict[int, Written] = {}  # generation -> the write its results wait for
        self._error: BaseException | None = None
        self._ready = threading.Event()
        self.start()
        self._ready.wait(30)
        self._raise()

    def run(self) -> None:
        try:
            conn = self.engine.connect().execution_options(isolation_level="AUTOCOMMIT")
        except BaseException as exc:  # noqa: BLE001 - reported to the runner on the next call
            self._error = exc
            self._ready.set()
            return
        try:
            gen_store.configure_result_connection(conn)
            self._ready.set()
            with Session(bind=conn, expire_on_commit=False) as session:
                while True:
                    batch = [self._queue.get()]
                    while batch[-1] is not None and len(batch) < self.max_batch:
                        try:  # whatever queued up meanwhile goes in the same transaction
                            batch.append(self._queue.get_nowait())
                        except queue.Empty:
                            break
                    stop = batch[-1] is None
                    try:
                        self._apply(session, [it for it in batch if it is not None])
                    finally:
                        for _ in batch:
                            self._queue.task_done()
                    if stop:
                        return
        finally:
            conn.close()

    def _apply(self, session: Session, batch: list[dict[str, Any] | Written]) -> None:
        """Store a batch in queue order: consecutive results as one executemany, each `Written` in
        its own transaction between them; after a failure nothing more is written."""
        results: list[dict[str, Any]] = []
        for item in [*batch, None]:
            if isinstance(item, dict):
                results.append(item)
                continue
            if results:
                self._store(session, results)
                results = []
            if item is None:
                return
            if self._error is None:
                self._error = item.run_on(self.engine)
            else:
                item.finish(self._error)

    def _store(self, session: Session, items: list[dict[str, Any]]) -> None:
        """Store results; those of a step whose offspring are still being inserted after the others
        (each key's results keep their order, which is all that "the first stored wins" reads)."""
        gens = {it["gen"] for it in items} & self._before.keys()
        waiting = {g for g in gens if not self._before[g].done}
        self._store_now(session, [it for it in items if it["gen"] not in waiting], gens - waiting)
        if waiting:
            self._store_now(session, [it for it in items if it["gen"] in waiting], waiting)

    def _store_now(self, session: Session, items: list[dict[str, Any]], after: set[int]) -> None:
        """Store results once the offspring of generations `after` are committed (none if one failed)."""
        if self._error is not None:
            return
        try:
            for g in sorted(after):
                self._before.pop(g).wait()  # raises what the insert raised (logged there)
            verdicts = gen_store.store_evaluations(session, items) if items else []
        except BaseException as exc:
            log.error("storing a result failed", exc_info=True)
            self._error = exc
            return
        for item, verdict in zip(items, verdicts, strict=True):
            if verdict == "conflict":
                self._conflicts.append((item["gen"], item["index"]))

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def put(self, **kwargs: Any) -> None:
        """Queue one result for storing (keyword arguments of `gen_store.store_evaluation`)."""
        self._raise()
        self._queue.put(kwargs)

    def call(self, write: Callable[[Session], None], *, name: str) -> Written:
        """Queue a write of something later results depend on (`write(session)`, one transaction on
        a session of its own), behind every result queued so far."""
        self._raise()
        item = Written(write, name)
        self._queue.put(item)
        return item

    def before(self, gen: int, write: Callable[[Session], None], *, name: str) -> Written:
        """Start `write` (one transaction on a session of its own) on a thread of its own; no result
        of generation `gen` is stored until it is committed. Call it before any such result is put."""
        self._raise()
        item = Written(write, name)
        self._before[gen] = item
        threading.Thread(target=item.run_on, args=(self.engine,), name=name, daemon=True).start()
        return item

    def flush(self) -> list[tuple[int, int]]:
        """Wait until every queued result is stored; return (gen, index) of refused (conflicting) ones."""
        self._queue.join()
        self._raise()
        conflicts, self._conflicts = self._conflicts, []
        return conflicts

    def close(self) -> None:
        if self.is_alive():
            self._queue.put(None)
            self.join(timeout=30)
