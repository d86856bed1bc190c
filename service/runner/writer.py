"""The result writer: stores each evaluation result the moment it arrives, on its own thread.

With a serial evaluator every database round trip would otherwise stall the next evaluation (on a
busy PostgreSQL a round trip is 1-3 ms). The writer takes results from a queue in arrival order and
writes them with one conditional UPDATE each on a dedicated autocommit connection, while the runner
goes on evaluating; results that queue up while a write is in progress (hundreds of workers) go
together as one executemany (one round trip), so the writer keeps up at thousands of results/s.
`flush()` is the barrier: the runner calls it before `tell`, before stopping, and it reports the
results that the database refused because a different one was stored first.

A SIGKILL can lose only results still in the queue (normally none, at most the last one or two);
they are evaluated again after the restart, which the at-least-once contract allows.
"""

from __future__ import annotations

import logging
import queue
import threading
from typing import Any

from sqlalchemy import Engine
from sqlalchemy.orm import Session

from service.storage import generations as gen_store

log = logging.getLogger("catgait.runner")


class ResultWriter(threading.Thread):
    """Single-consumer queue of `gen_store.store_evaluation` keyword arguments."""

    def __init__(self, engine: Engine, *, name: str = "result-writer", max_batch: int = 500) -> None:
        super().__init__(name=name, daemon=True)
        self.engine = engine
        self.max_batch = max_batch
        self._queue: queue.Queue[dict[str, Any] | None] = queue.Queue()
        self._conflicts: list[tuple[int, int]] = []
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
                    items = [it for it in batch if it is not None]
                    try:
                        if self._error is None and items:
                            verdicts = gen_store.store_evaluations(session, items)
                            for item, verdict in zip(items, verdicts, strict=True):
                                if verdict == "conflict":
                                    self._conflicts.append((item["gen"], item["index"]))
                    except BaseException as exc:
                        log.error("storing a result failed", exc_info=True)
                        self._error = exc
                    finally:
                        for _ in batch:
                            self._queue.task_done()
                    if stop:
                        return
        finally:
            conn.close()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def put(self, **kwargs: Any) -> None:
        """Queue one result for storing (keyword arguments of `gen_store.store_evaluation`)."""
        self._raise()
        self._queue.put(kwargs)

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
