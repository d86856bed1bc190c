"""Per-worker totals of each job's final evaluations, and an index of its problem evaluations.

The evaluations card (counts by status, failed or re-dispatched evaluations, per-worker throughput)
used to aggregate every evaluation row of a job: 2 million rows, tens of seconds, on a
thesis-sized job. From now on a generation commit adds its final evaluations to
`evaluation_workers` in the same transaction and advances `jobs.evaluations_final_gen`, and the
problem evaluations (failed, or dispatched more than once) are a partial index.

Backfill: for every job, the longest run of generations 1..u whose evaluation rows are all there
(one per offspring) and none of them pending is summed here and u becomes the job's
`evaluations_final_gen`; later generations are read row by row as before, until a commit takes
them in. This reads each existing evaluation row once.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-18
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0005"
down_revision = "0004"
branch_labels = None
depends_on = None

PROBLEM = sa.text("(status = 'failed' OR dispatches > 1)")

_jobs = sa.table("jobs", sa.column("id", sa.Integer()), sa.column("evaluations_final_gen", sa.Integer()))
_gens = sa.table("generations", sa.column("job_id", sa.Integer()), sa.column("gen", sa.Integer()),
                 sa.column("state", sa.String()), sa.column("n_offspring", sa.Integer()))
_ev = sa.table("evaluations", sa.column("job_id", sa.Integer()), sa.column("gen", sa.Integer()),
               sa.column("status", sa.String()), sa.column("worker", sa.String()),
               sa.column("duration_s", sa.Float()), sa.column("finished_at", sa.Float()))
_workers = sa.table("evaluation_workers", *(sa.column(c) for c in (
    "job_id", "no_worker", "worker", "evaluations", "failed", "busy_s", "first_at", "last_at")))


def _final_gen(conn: sa.Connection, job_id: int) -> int:
    """The largest u such that generations 1..u are committed with every evaluation final."""
    per_gen = (
        sa.select(_ev.c.gen, sa.func.count().label("n"),
                  sa.func.sum(sa.case((_ev.c.status == "pending", 1), else_=0)).label("pending"))
        .where(_ev.c.job_id == job_id).group_by(_ev.c.gen).subquery()
    )
    rows = conn.execute(
        sa.select(_gens.c.gen, _gens.c.state, _gens.c.n_offspring, per_gen.c.n, per_gen.c.pending)
        .outerjoin(per_gen, per_gen.c.gen == _gens.c.gen)
        .where(_gens.c.job_id == job_id).order_by(_gens.c.gen)
    ).all()
    upto = 0
    for gen, state, n_offspring, n, pending in rows:
        if gen != upto + 1 or state != "committed" or n != n_offspring or pending:
            break
        upto = gen
    return upto


def upgrade() -> None:
    op.create_table(
        "evaluation_workers",
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("no_worker", sa.Boolean(), nullable=False),
        sa.Column("worker", sa.String(length=200), nullable=False),
        sa.Column("evaluations", sa.Integer(), nullable=False),
        sa.Column("failed", sa.Integer(), nullable=False),
        sa.Column("busy_s", sa.Float(), nullable=False),
        sa.Column("first_at", sa.Float(), nullable=True),
        sa.Column("last_at", sa.Float(), nullable=True),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name="fk_evaluation_workers_job_id_jobs",
                                ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id", "no_worker", "worker", name="pk_evaluation_workers"),
    )
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("evaluations_final_gen", sa.Integer(), nullable=False, server_default="0"))
    op.create_index("ix_evaluations_problems", "evaluations", ["job_id", "gen", "idx", "status", "dispatches"],
                    sqlite_where=PROBLEM, postgresql_where=PROBLEM)
    conn = op.get_bind()
    for (job_id,) in conn.execute(sa.select(_jobs.c.id)).all():
        upto = _final_gen(conn, job_id)
        if upto == 0:
            continue
        e = _ev.c
        rows = conn.execute(
            sa.select(e.worker, sa.func.count(), sa.func.sum(sa.case((e.status == "failed", 1), else_=0)),
                      sa.func.coalesce(sa.func.sum(e.duration_s), 0.0), sa.func.min(e.finished_at),
                      sa.func.max(e.finished_at))
            .where(e.job_id == job_id, e.gen <= upto).group_by(e.worker)
        ).all()
        if rows:
            conn.execute(_workers.insert(), [
                {"job_id": job_id, "no_worker": w is None, "worker": w or "", "evaluations": int(n),
                 "failed": int(nf or 0), "busy_s": float(busy or 0.0), "first_at": first, "last_at": last}
                for w, n, nf, busy, first, last in rows
            ])
        conn.execute(_jobs.update().where(_jobs.c.id == job_id).values(evaluations_final_gen=upto))


def downgrade() -> None:
    op.drop_index("ix_evaluations_problems", table_name="evaluations")
    if op.get_bind().dialect.name == "sqlite":
        # not through a batch table copy: with foreign keys on, dropping the old jobs table would
        # cascade-delete every job's generations and evaluations
        op.execute("ALTER TABLE jobs DROP COLUMN evaluations_final_gen")
    else:
        op.drop_column("jobs", "evaluations_final_gen")
    op.drop_table("evaluation_workers")
