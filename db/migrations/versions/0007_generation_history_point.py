"""Each committed generation's convergence point, stored at commit: `generations.history_point`.

The convergence history scored every point it had not seen in Python (objective statistics and
hypervolume of the generation's F and CV, ≈ 1 ms per point), so the first history request of a
server process on a thesis-sized job cost 1–2 s. Both are functions of the generation's immutable F
and CV and of the job's reference point, which is the problem's own or the first feasible
generation's (known, and never changed, once that generation commits). From now on a commit stores
the point (`service.jobs.convergence.score_generation`) and the history only reads it.

Backfill: every committed generation of every job, oldest first, scored as its commit now would
(the reference carried from the first feasible generation on); each F and CV is read once. On
SQLite the column is placed among the scalars, before the array and genome blobs: a column after a
large blob is read by walking the blob's overflow pages (revision 0006), so the table is copied
once more.

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-18
"""

from __future__ import annotations

from typing import Any

import sqlalchemy as sa
from alembic import op

from service.jobs import convergence
from service.jobs.description import ProblemDescription
from service.storage.arrays import pack, unpack_kept

revision = "0007"
down_revision = "0006"
branch_labels = None
depends_on = None

ORDER = ("job_id", "gen", "state", "n_offspring", "n_iter", "n_eval", "keep_genomes", "created_at",
         "committed_at", "wall_s", "eval_s", "overhead_s", "rng_state", "history_point",
         "pop_f", "pop_cv", "pop_rank", "pop_g", "pop_crowding", "pop_origin", "offspring_x", "pop_x")

_jobs = sa.table("jobs", sa.column("id", sa.Integer()), sa.column("problem", sa.String()),
                 sa.column("problem_description", sa.JSON()))
_gens = sa.table("generations", sa.column("job_id", sa.Integer()), sa.column("gen", sa.Integer()),
                 sa.column("state", sa.String()), sa.column("pop_f", sa.LargeBinary()),
                 sa.column("pop_cv", sa.LargeBinary()), sa.column("history_point", sa.LargeBinary()))


def _points(conn: sa.Connection, job_id: int, problem: str, description: dict[str, Any]) -> list[dict[str, Any]]:
    """The points of a job's committed generations, as its commits would have stored them."""
    static = None
    if convergence.rule_for(problem) != convergence.FIRST_GEN_RULE:
        static = convergence.static_reference(problem, ProblemDescription.from_stored(description))
    ref: convergence.HVReference | None = None
    out = []
    rows = conn.execute(
        sa.select(_gens.c.gen, _gens.c.pop_f, _gens.c.pop_cv)
        .where(_gens.c.job_id == job_id, _gens.c.state == "committed").order_by(_gens.c.gen)
    )
    for gen, pop_f, pop_cv in rows:
        CV = unpack_kept(pop_cv).reshape(-1)
        F = unpack_kept(pop_f).reshape(len(CV), -1)
        ref = convergence.next_reference(static, ref, F, CV)
        point = convergence.encode_point(convergence.score_generation(F, CV, ref))
        out.append({"k_job": job_id, "k_gen": int(gen), "point": pack(point)})
    return out


def upgrade() -> None:
    column = sa.Column("history_point", sa.LargeBinary(), nullable=True)
    if op.get_bind().dialect.name == "sqlite":
        with op.batch_alter_table("generations", recreate="always", partial_reordering=[ORDER]) as batch:
            batch.add_column(column)
    else:
        op.add_column("generations", column)
    conn = op.get_bind()
    store = (
        _gens.update()
        .where(_gens.c.job_id == sa.bindparam("k_job"), _gens.c.gen == sa.bindparam("k_gen"))
        .values(history_point=sa.bindparam("point", type_=sa.LargeBinary()))
    )
    for job_id, problem, description in conn.execute(sa.select(_jobs.c.id, _jobs.c.problem,
                                                               _jobs.c.problem_description)).all():
        points = _points(conn, job_id, problem, description)
        if points:
            conn.execute(store, points)


def downgrade() -> None:
    # a plain DROP COLUMN on both: nothing else of the table changes, and SQLite's rewrites the rows in place
    op.execute("ALTER TABLE generations DROP COLUMN history_point")
