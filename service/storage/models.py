"""SQLAlchemy 2 ORM rows. The schema itself is owned by the Alembic migrations in db/migrations;
these classes must match the head revision (a test compares them).

All timestamps are seconds since the Unix epoch *from the database's clock* (`db_epoch()`), stored
as floats: lease expiry is compared on the server, so runners on machines with skewed clocks still
agree on who owns a job, and both dialects keep millisecond precision.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import (
    JSON,
    Boolean,
    Float,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    func,
    select,
    text,
)
from sqlalchemy.ext.compiler import compiles
from sqlalchemy.orm import DeclarativeBase, Mapped, Session, mapped_column
from sqlalchemy.sql.functions import FunctionElement

from service.jobs.description import ProblemDescription

NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class db_epoch(FunctionElement[float]):  # noqa: N801 - reads like the SQL function it is
    """The database server's current time in epoch seconds (float)."""

    type = Float()
    inherit_cache = True


@compiles(db_epoch, "postgresql")
def _epoch_pg(_element: Any, _compiler: Any, **_kw: Any) -> str:
    return "CAST(EXTRACT(EPOCH FROM clock_timestamp()) AS DOUBLE PRECISION)"


@compiles(db_epoch, "sqlite")
def _epoch_sqlite(_element: Any, _compiler: Any, **_kw: Any) -> str:
    return "((julianday('now') - 2440587.5) * 86400.0)"


def db_now(session: Session) -> float:
    """The database server's clock in epoch seconds."""
    return float(session.execute(select(db_epoch())).scalar_one())


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class JobRow(Base):
    """One optimisation job: its spec (immutable), status, lease and progress counters."""

    __tablename__ = "jobs"

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    name: Mapped[str | None] = mapped_column(String(200))
    problem: Mapped[str] = mapped_column(String(64))
    spec: Mapped[dict[str, Any]] = mapped_column(JSON)
    problem_description: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(16), index=True)
    lease_owner: Mapped[str | None] = mapped_column(String(200))
    lease_expires_at: Mapped[float | None] = mapped_column(Float)
    heartbeat_at: Mapped[float | None] = mapped_column(Float)
    created_at: Mapped[float] = mapped_column(Float)
    started_at: Mapped[float | None] = mapped_column(Float)
    finished_at: Mapped[float | None] = mapped_column(Float)
    updated_at: Mapped[float | None] = mapped_column(Float)
    generations_done: Mapped[int] = mapped_column(Integer, default=0)
    evaluations_done: Mapped[int] = mapped_column(Integer, default=0)
    claims: Mapped[int] = mapped_column(Integer, default=0)
    error: Mapped[str | None] = mapped_column(Text)
    # generations 1..this have only final evaluations, summed in `evaluation_workers` (migration 0005)
    evaluations_final_gen: Mapped[int] = mapped_column(Integer, default=0)

    __table_args__ = (Index("ix_jobs_claimable", "status", "lease_expires_at"),)

    @property
    def description(self) -> ProblemDescription:
        """`problem_description`, typed (what the problem was built as at submission)."""
        return ProblemDescription.from_stored(self.problem_description)


class GenerationRow(Base):
    """Generation `gen` of a job: its offspring (written before evaluation), then after commit its
    survivors (population arrays) and the algorithm state to continue from. Blobs are `arrays.pack`."""

    __tablename__ = "generations"

    # Column order matters on SQLite (migration 0006): a column after a large blob is read by walking
    # the blob's overflow pages, so the scalars and small arrays come first and the genomes last.
    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    gen: Mapped[int] = mapped_column(Integer, primary_key=True)
    state: Mapped[str] = mapped_column(String(16))  # pending | committed
    n_offspring: Mapped[int] = mapped_column(Integer)
    n_iter: Mapped[int | None] = mapped_column(Integer)
    n_eval: Mapped[int | None] = mapped_column(Integer)
    keep_genomes: Mapped[bool] = mapped_column(Boolean, default=False)
    created_at: Mapped[float] = mapped_column(Float)
    committed_at: Mapped[float | None] = mapped_column(Float)
    wall_s: Mapped[float | None] = mapped_column(Float)
    eval_s: Mapped[float | None] = mapped_column(Float)
    overhead_s: Mapped[float | None] = mapped_column(Float)
    rng_state: Mapped[str | None] = mapped_column(Text)
    # the convergence point scored at commit (`service.jobs.convergence.encode_point`; migration
    # 0007): the history reads it instead of scoring F and CV per point on its first read
    history_point: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_f: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_cv: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_rank: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_g: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_crowding: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_origin: Mapped[bytes | None] = mapped_column(LargeBinary)
    offspring_x: Mapped[bytes | None] = mapped_column(LargeBinary)
    pop_x: Mapped[bytes | None] = mapped_column(LargeBinary)


def stored(blob: Any) -> Any:
    """SQL: the blob column is not NULL. Asked through its length, which both databases know without
    reading the value: SQLite evaluates `x IS NOT NULL` by loading x, i.e. walking every overflow
    page of a 19 MB genome blob (0.37 s for 11 kept genomes, against 0.1 ms this way)."""
    return func.length(blob).is_not(None)


def problem_evaluation() -> Any:
    """An evaluation that failed after the evaluator's retries or was dispatched more than once, as
    SQL with literals: the partial index `ix_evaluations_problems` holds exactly these rows, and a
    query uses it only if it states this same condition (SQLite does not match a bound parameter
    against the index's literal). The index holds both columns too, so SQLite can answer from it alone."""
    return text("(status = 'failed' OR dispatches > 1)")  # parenthesised: it is ANDed into queries


class EvaluationRow(Base):
    """One offspring's evaluation, keyed by (job, generation, index). Written pending when sent to an
    evaluator, completed once; a completed result is never overwritten."""

    __tablename__ = "evaluations"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    gen: Mapped[int] = mapped_column(Integer, primary_key=True)
    idx: Mapped[int] = mapped_column(Integer, primary_key=True)
    status: Mapped[str] = mapped_column(String(16))  # pending | done | failed
    f: Mapped[bytes | None] = mapped_column(LargeBinary)
    g: Mapped[bytes | None] = mapped_column(LargeBinary)
    metrics: Mapped[dict[str, Any] | None] = mapped_column(JSON)
    error: Mapped[str | None] = mapped_column(Text)
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    dispatches: Mapped[int] = mapped_column(Integer, default=0)
    duration_s: Mapped[float | None] = mapped_column(Float)
    worker: Mapped[str | None] = mapped_column(String(200))
    dispatched_at: Mapped[float | None] = mapped_column(Float)
    finished_at: Mapped[float | None] = mapped_column(Float)

    __table_args__ = (
        Index("ix_evaluations_problems", "job_id", "gen", "idx", "status", "dispatches",
              sqlite_where=problem_evaluation(), postgresql_where=problem_evaluation()),
    )


class EvaluationWorkerRow(Base):
    """Per job and worker, the throughput over the job's final generations (1..`evaluations_final_gen`
    of the job; added by migration 0005): what the evaluations card would otherwise sum over every
    evaluation row. Added to in the transaction that commits a generation, so it never disagrees with
    the evaluation rows it sums. `worker` is '' and `no_worker` true for evaluations without a worker
    (a key column cannot be NULL)."""

    __tablename__ = "evaluation_workers"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    no_worker: Mapped[bool] = mapped_column(Boolean, primary_key=True)
    worker: Mapped[str] = mapped_column(String(200), primary_key=True)
    evaluations: Mapped[int] = mapped_column(Integer)
    failed: Mapped[int] = mapped_column(Integer)
    busy_s: Mapped[float] = mapped_column(Float)
    first_at: Mapped[float | None] = mapped_column(Float)
    last_at: Mapped[float | None] = mapped_column(Float)


class ArchiveRow(Base):
    """A member of the job's bounded Pareto archive (feasible non-dominated individuals seen so far);
    added by migration 0002. Its genome is kept even when its generation's genomes are pruned."""

    __tablename__ = "archive"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    gen: Mapped[int] = mapped_column(Integer, primary_key=True)
    idx: Mapped[int] = mapped_column(Integer, primary_key=True)
    x: Mapped[bytes] = mapped_column(LargeBinary)
    f: Mapped[bytes] = mapped_column(LargeBinary)
    g: Mapped[bytes] = mapped_column(LargeBinary)
    added_in_gen: Mapped[int] = mapped_column(Integer)


class FrontGenomeRow(Base):
    """The genome of evaluation (gen, idx) of a job that was on the first front of some committed
    generation (the first such generation: `first_front_gen`); added by migration 0003. Kept whatever
    retention prunes, so every point of every past front can be opened."""

    __tablename__ = "front_genomes"

    job_id: Mapped[int] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    gen: Mapped[int] = mapped_column(Integer, primary_key=True)
    idx: Mapped[int] = mapped_column(Integer, primary_key=True)
    x: Mapped[bytes] = mapped_column(LargeBinary)
    first_front_gen: Mapped[int] = mapped_column(Integer)


# Survivor arrays of a committed generation: attribute name (AlgorithmState / Population) -> column.
POPULATION_COLUMNS: dict[str, str] = {
    "X": "pop_x", "F": "pop_f", "G": "pop_g", "CV": "pop_cv",
    "rank": "pop_rank", "crowding": "pop_crowding", "origin": "pop_origin",
}


def population_values(state: Any) -> dict[str, bytes | None]:
    """Column values for the survivor arrays of `state` (one place for the array <-> column map)."""
    from service.storage.arrays import pack

    return {column: pack(getattr(state, attr)) for attr, column in POPULATION_COLUMNS.items()}


def population_arrays(row: GenerationRow) -> dict[str, Any]:
    """The survivor arrays of a generation row, keyed by attribute name (None where pruned)."""
    from service.storage.arrays import unpack

    return {attr: unpack(getattr(row, column)) for attr, column in POPULATION_COLUMNS.items()}
