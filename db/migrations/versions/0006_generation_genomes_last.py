"""SQLite: the generations table rebuilt with its genome blobs as the last columns.

SQLite stores a row's columns in order, and a large value's bytes in a chain of overflow pages
that can only be walked page by page: reading any column after `offspring_x` / `pop_x` walked the
whole 19 MB chain of every kept genome blob (population 1000 x 2407 genes). The convergence
history reads every generation's counters, objectives and CV, so on a thesis-sized job a first
history request spent about a second walking the keyframes' genomes. With the genomes last, every
other column is read without touching them. Nothing else changes: same columns, constraints and
values (a copy of the table, within the migration's transaction). PostgreSQL keeps large values
out of line (TOAST) whatever their column's position, so there this revision does nothing.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-18
"""

from __future__ import annotations

from alembic import op

revision = "0006"
down_revision = "0005"
branch_labels = None
depends_on = None

SCALARS = ("job_id", "gen", "state", "n_offspring", "n_iter", "n_eval", "keep_genomes", "created_at",
           "committed_at", "wall_s", "eval_s", "overhead_s", "rng_state")
SMALL_ARRAYS = ("pop_f", "pop_cv", "pop_rank", "pop_g", "pop_crowding", "pop_origin")
GENOMES = ("offspring_x", "pop_x")
OLD_ORDER = ("job_id", "gen", "state", "n_offspring", "offspring_x", "pop_x", "pop_f", "pop_g", "pop_cv",
             "pop_rank", "pop_crowding", "pop_origin", "rng_state", "n_iter", "n_eval", "keep_genomes",
             "created_at", "committed_at", "wall_s", "eval_s", "overhead_s")


def _rebuild(order: tuple[str, ...]) -> None:
    if op.get_bind().dialect.name != "sqlite":
        return
    # nothing references `generations`, so dropping the old copy (foreign keys on) deletes nothing else
    with op.batch_alter_table("generations", recreate="always", partial_reordering=[order]):
        pass


def upgrade() -> None:
    _rebuild(SCALARS + SMALL_ARRAYS + GENOMES)


def downgrade() -> None:
    _rebuild(OLD_ORDER)
