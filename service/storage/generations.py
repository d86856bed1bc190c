"""The runner's writes of a job's generations and evaluation results: offspring stored before they
are evaluated, each result stored once, a generation committed in one transaction (what the runner
reads back to go on is in `reads.resume`).

The rules every write here follows (lease fencing, immutability, idempotent results) are the storage
contract stated in `repository.py` and docs/storage.md; the transaction helper and the lease fence
come from there.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import Connection, Integer, bindparam, case, delete, func, insert, literal, select, tuple_, update
from sqlalchemy.dialects import postgresql
from sqlalchemy.dialects.postgresql import ARRAY
from sqlalchemy.dialects.postgresql import insert as pg_insert
from sqlalchemy.dialects.sqlite import insert as sqlite_insert
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from service.jobs import convergence
from service.jobs.state import AlgorithmState
from service.storage.arrays import pack, rng_state_to_json, unpack
from service.storage.engine import dumps_json
from service.storage.models import (
    ArchiveRow,
    EvaluationRow,
    EvaluationWorkerRow,
    FrontGenomeRow,
    GenerationRow,
    JobRow,
    db_epoch,
    population_values,
)
from service.storage.reads.populations import commit_reference
from service.storage.repository import LeaseLost, StorageError, Undo, db_now, dialect, fence, reading, transaction


@dataclass(frozen=True)
class ArchiveUpdate:
    """Pareto-archive change of one commit: keys to drop, and new members with their genomes."""

    remove: Sequence[tuple[int, int]]
    add_keys: Sequence[tuple[int, int]]
    add_x: np.ndarray
    add_f: np.ndarray
    add_g: np.ndarray


def store_offspring(
    session: Session, *, job_id: int, owner: str, gen: int, x: np.ndarray, keep_genomes: bool
) -> np.ndarray:
    """Record generation `gen`'s offspring before any of them is evaluated; returns the stored ones
    (which win: after a crash the restored algorithm must ask for exactly these)."""
    with reading(session):
        existing = session.execute(
            select(GenerationRow.offspring_x, GenerationRow.state).where(
                GenerationRow.job_id == job_id, GenerationRow.gen == gen
            )
        ).one_or_none()
    if existing is not None:
        stored = unpack(existing.offspring_x)
        if stored is None:
            raise StorageError(f"job {job_id} generation {gen} is {existing.state} and its offspring pruned")
        return stored
    try:
        with transaction(session):
            if not fence(session, job_id=job_id, owner=owner):
                raise LeaseLost(f"job {job_id}: lease lost before storing generation {gen}")
            session.add(
                GenerationRow(
                    job_id=job_id,
                    gen=gen,
                    state="pending",
                    n_offspring=len(x),
                    offspring_x=pack(x),
                    keep_genomes=keep_genomes,
                    created_at=db_now(session),
                )
            )
    except IntegrityError:  # someone else stored it first: theirs is authoritative
        return store_offspring(session, job_id=job_id, owner=owner, gen=gen, x=x, keep_genomes=keep_genomes)
    return np.asarray(x, dtype=np.float64)


def mark_dispatched(session: Session, *, job_id: int, gen: int, indices: Iterable[int]) -> None:
    """Create (or count another dispatch of) pending evaluation rows, just before evaluation starts."""
    idx = [int(i) for i in indices]
    if not idx:
        return
    with transaction(session):
        if dialect(session) == "postgresql":
            # one statement over an array of indices: the same rows as the executemany below, without
            # a parameter set (and its Python processing) per row
            session.connection().execute(_MARK_DISPATCHED_PG, {"m_job": job_id, "m_gen": gen, "m_idx": idx})
            return
        rows = [
            {"job_id": job_id, "gen": gen, "idx": i, "status": "pending", "attempts": 0, "dispatches": 1}
            for i in idx
        ]
        session.execute(_MARK_DISPATCHED_SQLITE, rows)


def _mark_dispatched(insert_of: Any, source: Any = None) -> Any:
    """The upsert of pending rows: a new row counts one dispatch, a pending one another."""
    stmt = insert_of(EvaluationRow)
    if source is None:
        stmt = stmt.values(dispatched_at=db_epoch())
    else:
        stmt = stmt.from_select(["job_id", "gen", "idx", "status", "attempts", "dispatches", "dispatched_at"], source)
    return stmt.on_conflict_do_update(
        index_elements=["job_id", "gen", "idx"],
        set_={"dispatches": EvaluationRow.dispatches + 1, "dispatched_at": db_epoch()},
        where=EvaluationRow.status == "pending",
    )


_MARK_DISPATCHED_SQLITE = _mark_dispatched(sqlite_insert)
_MARK_DISPATCHED_PG = _mark_dispatched(
    pg_insert,
    select(
        bindparam("m_job", type_=Integer), bindparam("m_gen", type_=Integer),
        func.unnest(bindparam("m_idx", type_=ARRAY(Integer))), literal("pending"), literal(0), literal(1), db_epoch(),
    ),
)


_EV = EvaluationRow.__table__
_EV_KEY = (_EV.c.job_id == bindparam("k_job"), _EV.c.gen == bindparam("k_gen"), _EV.c.idx == bindparam("k_idx"))
_RESULT_COLS = ("status", "f", "g", "metrics", "error", "attempts", "duration_s", "worker")
# built once: the per-result write is the runner's hot path (<= 1 ms per evaluation all told)
_STORE_RESULT = (
    update(_EV)
    .where(*_EV_KEY, _EV.c.status == "pending")
    .values(**{c: bindparam(f"v_{c}", type_=_EV.c[c].type) for c in _RESULT_COLS}, finished_at=db_epoch())
)
_INSERT_RESULT = insert(_EV).values(
    **{c: bindparam(f"v_{c}", type_=_EV.c[c].type) for c in _RESULT_COLS},
    job_id=bindparam("k_job"), gen=bindparam("k_gen"), idx=bindparam("k_idx"), dispatches=0,
    finished_at=db_epoch(),
)
_READ_RESULT = select(_EV.c.status, _EV.c.f, _EV.c.g).where(*_EV_KEY)


def store_evaluation(
    session: Session,
    *,
    job_id: int,
    gen: int,
    index: int,
    f: np.ndarray,
    g: np.ndarray,
    failed: bool = False,
    metrics: dict[str, Any] | None = None,
    error: str | None = None,
    attempts: int = 1,
    duration_s: float | None = None,
    worker: str | None = None,
) -> str:
    """Store one result, idempotently on (job, gen, index): 'stored' the first time, 'duplicate' when
    the same result was already there, 'conflict' when a different one was (the first one stays)."""
    fb, gb = pack(np.asarray(f, dtype=np.float64)), pack(np.asarray(g, dtype=np.float64))
    status = "failed" if failed else "done"
    params = {
        "k_job": job_id, "k_gen": gen, "k_idx": index, "v_status": status, "v_f": fb, "v_g": gb,
        "v_metrics": metrics, "v_error": error, "v_attempts": attempts, "v_duration_s": duration_s,
        "v_worker": worker,
    }
    try:
        with transaction(session):
            conn = session.connection()
            if conn.execute(_STORE_RESULT, params).rowcount == 1:
                return "stored"
            row = conn.execute(_READ_RESULT, params).one_or_none()
            if row is None:
                conn.execute(_INSERT_RESULT, params)
                return "stored"
            raise Undo  # already there: nothing to write, only to compare
    except IntegrityError:  # inserted by another writer between our read and our insert: compare with it
        return store_evaluation(
            session, job_id=job_id, gen=gen, index=index, f=f, g=g, failed=failed, metrics=metrics,
            error=error, attempts=attempts, duration_s=duration_s, worker=worker,
        )
    same = row.status == status and bytes(row.f) == fb and bytes(row.g) == gb
    return "duplicate" if same else "conflict"


def configure_result_connection(conn: Connection) -> None:
    """Settings of the connection that stores results (the runner's result writer, autocommit).

    PostgreSQL: results lost on a *server* crash only cost re-evaluation (docs/storage.md), so commits
    do not wait for the WAL flush. And every batch is planned with its own values: psycopg prepares a
    statement after 5 executions, and PostgreSQL then may keep one generic plan, made with the
    statistics of the moment. Planned while the job's table was nearly empty, the batch UPDATE's
    generic plan joins the batch against a sequential scan of every pending row, a cost of batch ×
    in flight (measured: 40–146 ms per batch of 30–500 at 700–1400 pending, so the writer fell
    behind the results); planned with the batch's values it looks each row up in the primary key."""
    if conn.dialect.name == "postgresql":
        conn.exec_driver_sql("SET synchronous_commit TO off")
        conn.exec_driver_sql("SET plan_cache_mode TO force_custom_plan")


def store_evaluations(session: Session, items: Sequence[dict[str, Any]]) -> list[str]:
    """Store many results (keyword arguments of `store_evaluation` each) with one executemany of the
    conditional UPDATE (one round trip). If any of them was not a plain first store (a retry, a
    resumed run, no pending row), the rest is rolled back and all are stored one by one: on an
    autocommit connection the rows already updated then come back as 'duplicate', which is what
    they are; only 'conflict' changes what the runner does, and that verdict is exact either way."""
    if not items:
        return []
    conn = session.connection()
    if len(items) > 1 and conn.dialect.name == "postgresql":
        with transaction(session):
            if conn.exec_driver_sql(_STORE_RESULTS_PG, _result_arrays(items)).rowcount == len(items):
                return ["stored"] * len(items)
            raise Undo
        return [store_evaluation(session, **it) for it in items]
    if len(items) > 1 and conn.dialect.supports_sane_multi_rowcount:
        params = []
        for it in items:
            params.append({
                "k_job": it["job_id"], "k_gen": it["gen"], "k_idx": it["index"],
                "v_status": "failed" if it.get("failed") else "done",
                "v_f": pack(np.asarray(it["f"], dtype=np.float64)), "v_g": pack(np.asarray(it["g"], dtype=np.float64)),
                "v_metrics": it.get("metrics"), "v_error": it.get("error"), "v_attempts": it.get("attempts", 1),
                "v_duration_s": it.get("duration_s"), "v_worker": it.get("worker"),
            })
        with transaction(session):
            if conn.execute(_STORE_RESULT, params).rowcount == len(params):
                return ["stored"] * len(params)
            raise Undo
    return [store_evaluation(session, **it) for it in items]


# The same conditional UPDATE as `_STORE_RESULT` for a whole batch in one statement, its rows given as
# arrays (one parameter per column instead of a parameter set per result): PostgreSQL updates each
# pending row once, so the row count says whether every result was a plain first store.
_STORE_RESULTS_PG = (
    "UPDATE evaluations AS e SET status = v.status, f = v.f, g = v.g, metrics = CAST(v.metrics AS JSON), "
    "error = v.error, attempts = v.attempts, duration_s = v.duration_s, worker = v.worker, finished_at = "
    + str(db_epoch().compile(dialect=postgresql.dialect()))
    + " FROM unnest(%(job)b::INTEGER[], %(gen)b::INTEGER[], %(idx)b::INTEGER[], %(status)b::TEXT[], "
    "%(f)b::BYTEA[], %(g)b::BYTEA[], %(metrics)b::TEXT[], %(error)b::TEXT[], %(attempts)b::INTEGER[], "
    "%(duration_s)b::DOUBLE PRECISION[], %(worker)b::TEXT[]) "
    "AS v(job_id, gen, idx, status, f, g, metrics, error, attempts, duration_s, worker) "
    "WHERE e.job_id = v.job_id AND e.gen = v.gen AND e.idx = v.idx AND e.status = 'pending'"
)


def _result_arrays(items: Sequence[dict[str, Any]]) -> dict[str, list[Any]]:
    """The batch's columns as lists, each value as `_STORE_RESULT` would bind it (metrics with the
    engines' JSON serializer, `dumps_json`, so the stored text is the same)."""
    return {
        "job": [it["job_id"] for it in items],
        "gen": [it["gen"] for it in items],
        "idx": [it["index"] for it in items],
        "status": ["failed" if it.get("failed") else "done" for it in items],
        "f": [pack(np.asarray(it["f"], dtype=np.float64)) for it in items],
        "g": [pack(np.asarray(it["g"], dtype=np.float64)) for it in items],
        "metrics": [dumps_json(it.get("metrics")) for it in items],
        "error": [it.get("error") for it in items],
        "attempts": [it.get("attempts", 1) for it in items],
        "duration_s": [it.get("duration_s") for it in items],
        "worker": [it.get("worker") for it in items],
    }


def commit_generation(
    session: Session,
    *,
    job_id: int,
    owner: str,
    state: AlgorithmState,
    archive: ArchiveUpdate | None = None,
    wall_s: float | None = None,
    eval_s: float | None = None,
    keep_offspring_of: Collection[int] | None = None,
) -> None:
    """Commit generation `state.gen` in one transaction: survivors + algorithm state + counters, the
    archive change, and retention pruning. Raises LeaseLost (and changes nothing) if not the owner.

    `keep_offspring_of` (steady-state mode): generations whose offspring are still being evaluated;
    their genomes stay, and those of every other non-keyframe generation up to `state.gen` go."""
    with transaction(session):
        _commit_generation(
            session, job_id=job_id, owner=owner, state=state, archive=archive, wall_s=wall_s, eval_s=eval_s,
            keep_offspring_of=keep_offspring_of,
        )


def _commit_generation(
    session: Session,
    *,
    job_id: int,
    owner: str,
    state: AlgorithmState,
    archive: ArchiveUpdate | None,
    wall_s: float | None,
    eval_s: float | None,
    keep_offspring_of: Collection[int] | None,
) -> None:
    """The statements of `commit_generation` (inside its transaction: any raise undoes them all)."""
    gen = state.gen
    ok = fence(
        session,
        job_id=job_id,
        owner=owner,
        extra=JobRow.generations_done == gen - 1,
        generations_done=gen,
        evaluations_done=state.n_eval,
    )
    if not ok:
        raise LeaseLost(f"job {job_id}: cannot commit generation {gen} (lease lost or already committed)")
    overhead = None if wall_s is None or eval_s is None else max(0.0, wall_s - eval_s)
    # scored now, so that no history read has to (F and CV of a committed generation never change)
    CV = np.asarray(state.CV, dtype=np.float64).reshape(-1)
    F = np.asarray(state.F, dtype=np.float64).reshape(len(CV), -1)
    point = convergence.score_generation(F, CV, commit_reference(session, job_id=job_id, gen=gen, F=F, CV=CV))
    res = session.execute(
        update(GenerationRow)
        .where(GenerationRow.job_id == job_id, GenerationRow.gen == gen, GenerationRow.state == "pending")
        .values(
            state="committed",
            **population_values(state),
            rng_state=rng_state_to_json(state.rng_state),
            n_iter=state.n_iter,
            n_eval=state.n_eval,
            committed_at=db_epoch(),
            wall_s=wall_s,
            eval_s=eval_s,
            overhead_s=overhead,
            history_point=pack(convergence.encode_point(point)),
        )
    )
    if res.rowcount != 1:
        raise StorageError(f"job {job_id}: generation {gen} has no pending offspring to commit")
    # retention: genomes of non-keyframe generations go once something newer holds the population
    if keep_offspring_of is None:
        session.execute(
            update(GenerationRow)
            .where(GenerationRow.job_id == job_id, GenerationRow.gen == gen, GenerationRow.keep_genomes.is_(False))
            .values(offspring_x=None)
        )
    else:
        session.execute(
            update(GenerationRow)
            .where(
                GenerationRow.job_id == job_id,
                GenerationRow.gen <= gen,
                GenerationRow.keep_genomes.is_(False),
                GenerationRow.offspring_x.is_not(None),
                GenerationRow.gen.not_in([int(g) for g in keep_offspring_of]),
            )
            .values(offspring_x=None)
        )
    session.execute(
        update(GenerationRow)
        .where(
            GenerationRow.job_id == job_id,
            GenerationRow.gen < gen,
            GenerationRow.keep_genomes.is_(False),
            GenerationRow.pop_x.is_not(None),
        )
        .values(pop_x=None)
    )
    _keep_front_genomes(session, job_id=job_id, state=state)
    _add_final_evaluations(session, job_id=job_id, gen=gen, in_flight=keep_offspring_of)
    if archive is not None:
        if archive.remove:
            session.execute(
                delete(ArchiveRow).where(
                    ArchiveRow.job_id == job_id,
                    tuple_(ArchiveRow.gen, ArchiveRow.idx).in_([(int(g), int(i)) for g, i in archive.remove]),
                )
            )
        if len(archive.add_keys):
            session.execute(
                insert(ArchiveRow),
                [
                    {
                        "job_id": job_id,
                        "gen": int(k[0]),
                        "idx": int(k[1]),
                        "x": pack(archive.add_x[j]),
                        "f": pack(archive.add_f[j]),
                        "g": pack(archive.add_g[j]),
                        "added_in_gen": gen,
                    }
                    for j, k in enumerate(archive.add_keys)
                ],
            )


def _keep_front_genomes(session: Session, *, job_id: int, state: AlgorithmState) -> None:
    """Store the genomes of generation `state.gen`'s first front (rank 0) that are not stored yet, in
    the commit's transaction: retention never takes a front point's genome away."""
    rank = np.asarray(state.rank).reshape(-1)
    on_front = np.flatnonzero(rank == 0)
    if not len(on_front):
        return
    origin = np.asarray(state.origin, dtype=np.int64).reshape(-1, 2)
    keys = {(int(origin[k, 0]), int(origin[k, 1])): k for k in on_front}
    gens = sorted({g for g, _ in keys})
    have = {
        (int(g), int(i))
        for g, i in session.execute(
            select(FrontGenomeRow.gen, FrontGenomeRow.idx).where(
                FrontGenomeRow.job_id == job_id, FrontGenomeRow.gen.in_(gens)
            )
        )
    }
    X = np.asarray(state.X, dtype=np.float64).reshape(len(rank), -1)
    new = [
        {"job_id": job_id, "gen": g, "idx": i, "x": pack(X[k]), "first_front_gen": state.gen}
        for (g, i), k in keys.items()
        if (g, i) not in have
    ]
    if new:
        session.execute(insert(FrontGenomeRow), new)


_JOB, _LO, _HI = bindparam("job"), bindparam("lo"), bindparam("hi")
# built once, like the per-result statements: building them on each commit cost more than running them
_FINAL_GEN = select(JobRow.evaluations_final_gen).where(JobRow.id == _JOB)
_SIZES = select(GenerationRow.gen, GenerationRow.n_offspring).where(
    GenerationRow.job_id == _JOB, GenerationRow.gen > _LO, GenerationRow.gen <= _HI, GenerationRow.state == "committed")
_E = EvaluationRow
_PER_GEN_AND_WORKER = (
    select(_E.gen, _E.worker, func.count(), func.sum(case((_E.status == "pending", 1), else_=0)),
           func.sum(case((_E.status == "failed", 1), else_=0)), func.sum(_E.duration_s),
           func.min(_E.finished_at), func.max(_E.finished_at))
    .where(_E.job_id == _JOB, _E.gen > _LO, _E.gen <= _HI)
    .group_by(_E.gen, _E.worker)
    .order_by(_E.gen)
)
_SET_FINAL_GEN = update(JobRow).where(JobRow.id == _JOB).values(evaluations_final_gen=bindparam("final"))


def _add_final_evaluations(session: Session, *, job_id: int, gen: int, in_flight: Collection[int] | None) -> None:
    """Add the evaluations that became final with this commit to the job's `evaluation_workers` totals
    and advance `evaluations_final_gen` over them, in the commit's transaction. A generation is final
    once it is committed and holds one result per offspring, none pending: those rows never change
    again (a result is stored once; a dispatch only counts on a pending row). In steady-state mode
    nothing older than the oldest generation still `in_flight` can be (it is not final yet)."""
    conn = session.connection()
    upto = int(conn.execute(_FINAL_GEN, {"job": job_id}).scalar_one())
    hi = gen if not in_flight else min(gen, min(int(g) for g in in_flight) - 1)
    if hi <= upto:
        return
    span = {"job": job_id, "lo": upto, "hi": hi}
    sizes = {int(g): int(n) for g, n in conn.execute(_SIZES, span)}
    rows = conn.execute(_PER_GEN_AND_WORKER, span).all()
    per_gen: dict[int, list[int]] = {}
    for r in rows:
        acc = per_gen.setdefault(int(r[0]), [0, 0])
        acc[0] += int(r[2])
        acc[1] += int(r[3] or 0)
    final = upto
    while final < hi and per_gen.get(final + 1, [0, 1]) == [sizes.get(final + 1, -1), 0]:
        final += 1
    if final == upto:
        return
    totals: dict[str | None, list[Any]] = {}
    for g, worker, n, _pending, failed, busy, first, last in rows:
        if g > final:
            break
        acc = totals.setdefault(worker, [0, 0, 0.0, None, None])
        acc[0] += int(n)
        acc[1] += int(failed or 0)
        acc[2] += float(busy or 0.0)
        acc[3] = first if acc[3] is None else (acc[3] if first is None else min(acc[3], first))
        acc[4] = last if acc[4] is None else (acc[4] if last is None else max(acc[4], last))
    if totals:
        conn.execute(_ADD_WORKER_TOTALS[dialect(session)], [
            {"job_id": job_id, "no_worker": w is None, "worker": w or "", "evaluations": n, "failed": nf,
             "busy_s": busy, "first_at": first, "last_at": last}
            for w, (n, nf, busy, first, last) in totals.items()
        ])
    conn.execute(_SET_FINAL_GEN, {"job": job_id, "final": final})


def _add_worker_totals(dialect_insert: Any) -> Any:
    """INSERT ... ON CONFLICT that adds a worker's new final evaluations to its stored totals."""
    t = EvaluationWorkerRow
    stmt = dialect_insert(t)
    new = stmt.excluded

    def earliest(a: Any, b: Any) -> Any:
        return case((a.is_(None), b), (b.is_(None), a), (b < a, b), else_=a)

    def latest(a: Any, b: Any) -> Any:
        return case((a.is_(None), b), (b.is_(None), a), (b > a, b), else_=a)

    return stmt.on_conflict_do_update(
        index_elements=["job_id", "no_worker", "worker"],
        set_={"evaluations": t.evaluations + new.evaluations, "failed": t.failed + new.failed,
              "busy_s": t.busy_s + new.busy_s, "first_at": earliest(t.first_at, new.first_at),
              "last_at": latest(t.last_at, new.last_at)},
    )


_ADD_WORKER_TOTALS = {"postgresql": _add_worker_totals(pg_insert), "sqlite": _add_worker_totals(sqlite_insert)}
