"""Genomes of every individual that was on some committed generation's first front.

Retention prunes a generation's population genomes once a newer one is committed; these rows keep the
genomes of its first front (deduplicated by evaluation), so every point on every past front can still
be opened, re-simulated and downloaded. Existing jobs get none for their already pruned generations.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-15
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0003"
down_revision = "0002"
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "front_genomes",
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("gen", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("x", sa.LargeBinary(), nullable=False),
        sa.Column("first_front_gen", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name="fk_front_genomes_job_id_jobs", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id", "gen", "idx", name="pk_front_genomes"),
    )


def downgrade() -> None:
    op.drop_table("front_genomes")
