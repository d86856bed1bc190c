"""Initial schema: jobs, generations (offspring + committed population), evaluations.

Revision ID: 0001
Revises:
Create Date: 2025-01-01
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = "0001"
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        "jobs",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("name", sa.String(200)),
        sa.Column("problem", sa.String(64), nullable=False),
        sa.Column("spec", sa.JSON(), nullable=False),
        sa.Column("problem_description", sa.JSON(), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("lease_owner", sa.String(200)),
        sa.Column("lease_expires_at", sa.Float()),
        sa.Column("heartbeat_at", sa.Float()),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("started_at", sa.Float()),
        sa.Column("finished_at", sa.Float()),
        sa.Column("updated_at", sa.Float()),
        sa.Column("generations_done", sa.Integer(), nullable=False),
        sa.Column("evaluations_done", sa.Integer(), nullable=False),
        sa.Column("error", sa.Text()),
        sa.PrimaryKeyConstraint("id", name="pk_jobs"),
    )
    op.create_index("ix_jobs_status", "jobs", ["status"])
    op.create_table(
        "generations",
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("gen", sa.Integer(), nullable=False),
        sa.Column("state", sa.String(16), nullable=False),
        sa.Column("n_offspring", sa.Integer(), nullable=False),
        sa.Column("offspring_x", sa.LargeBinary()),
        sa.Column("pop_x", sa.LargeBinary()),
        sa.Column("pop_f", sa.LargeBinary()),
        sa.Column("pop_g", sa.LargeBinary()),
        sa.Column("pop_cv", sa.LargeBinary()),
        sa.Column("pop_rank", sa.LargeBinary()),
        sa.Column("pop_crowding", sa.LargeBinary()),
        sa.Column("pop_origin", sa.LargeBinary()),
        sa.Column("rng_state", sa.Text()),
        sa.Column("n_iter", sa.Integer()),
        sa.Column("n_eval", sa.Integer()),
        sa.Column("keep_genomes", sa.Boolean(), nullable=False),
        sa.Column("created_at", sa.Float(), nullable=False),
        sa.Column("committed_at", sa.Float()),
        sa.Column("wall_s", sa.Float()),
        sa.Column("eval_s", sa.Float()),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name="fk_generations_job_id_jobs", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id", "gen", name="pk_generations"),
    )
    op.create_table(
        "evaluations",
        sa.Column("job_id", sa.Integer(), nullable=False),
        sa.Column("gen", sa.Integer(), nullable=False),
        sa.Column("idx", sa.Integer(), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("f", sa.LargeBinary()),
        sa.Column("g", sa.LargeBinary()),
        sa.Column("metrics", sa.JSON()),
        sa.Column("error", sa.Text()),
        sa.Column("attempts", sa.Integer(), nullable=False),
        sa.Column("dispatches", sa.Integer(), nullable=False),
        sa.Column("duration_s", sa.Float()),
        sa.Column("worker", sa.String(200)),
        sa.Column("dispatched_at", sa.Float()),
        sa.Column("finished_at", sa.Float()),
        sa.ForeignKeyConstraint(["job_id"], ["jobs.id"], name="fk_evaluations_job_id_jobs", ondelete="CASCADE"),
        sa.PrimaryKeyConstraint("job_id", "gen", "idx", name="pk_evaluations"),
    )


def downgrade() -> None:
    op.drop_table("evaluations")
    op.drop_table("generations")
    op.drop_index("ix_jobs_status", table_name="jobs")
    op.drop_table("jobs")
