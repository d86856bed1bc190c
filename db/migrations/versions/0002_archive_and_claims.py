"""Pareto archive table, claim counter, per-generation runner overhead, claimable-jobs index.

Existing jobs get claims = 0 and no archive rows (the runner rebuilds the archive from the next
committed generation on).

Revision ID: 0002
Revises: 0001
Create Date: 2025-01-02
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0002"
down_revision = "0001"
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table("jobs") as batch:
        batch.add_column(sa.Column("claims", sa.Integer(), nullable=False, server_default="0"))
    op.create_index("ix_jobs_claimable", "jobs", ["status", "lease_expires_at"])
    with op.batch_alter_table("generations") as batch:
        batch.add_column(sa.Column("overhead_s", sa.Float()))
    op.create_table(
        "archive",
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("gen", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("x", sa.LargeBinary(), nullable=False),
        sa.Column("f", sa.LargeBinary(), nullable=False),
        sa.Column("g", sa.LargeBinary(), nullable=False),
        sa.Column("added_in_gen", sa.Integer(), nullable=False),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name="fk_archive_job_id_jobs", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id", "gen", "idx", name="pk_archive"),
    )


def downgrade() -> None:
    op.drop_table("archive")
    with op.batch_alter_table("generations") as batch:
        batch.drop_column("overhead_s")
    op.drop_index("ix_jobs_claimable", table_name="jobs")
    with op.batch_alter_table("jobs") as batch:
        batch.drop_column("claims")
