"""One spelling for a rollout's trial length: the job spec's `trial_seconds`.

Jobs used to accept it either as `trial_seconds` or as `problem_config.seconds`; specs now refuse the
second. Stored specs that used it are rewritten to the first, so every stored job reads and resumes
under the spec rules of today. The problem description (the config the problem was built from, which
a resumed runner rebuilds it from) is untouched, so no job's problem changes. Downgrade keeps the new
spelling: the older code reads `trial_seconds` as well.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-15
"""

from __future__ import annotations

import json
from typing import Any

import sqlalchemy as sa
from alembic import op

revision = "0004"
down_revision = "0003"
branch_labels = None
depends_on = None

_jobs = sa.table("jobs", sa.column("id", sa.Integer()), sa.column("spec", sa.JSON()))


def one_trial_length(spec: dict[str, Any]) -> dict[str, Any] | None:
    """`spec` with `problem_config.seconds` moved to `trial_seconds`; None when there is nothing to move."""
    config = dict(spec.get("problem_config") or {})
    if "seconds" not in config:
        return None
    seconds = config.pop("seconds")
    return {**spec, "problem_config": config, "trial_seconds": seconds}


def upgrade() -> None:
    conn = op.get_bind()
    for job_id, spec in conn.execute(sa.select(_jobs.c.id, _jobs.c.spec)).all():
        data = json.loads(spec) if isinstance(spec, str) else spec
        new = one_trial_length(data or {})
        if new is not None:
            conn.execute(_jobs.update().where(_jobs.c.id == job_id).values(spec=new))


def downgrade() -> None:
    pass
