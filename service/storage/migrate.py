"""Run the Alembic migrations in db/migrations from anywhere (no alembic.ini or cwd needed)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

from service.storage.engine import create_db_engine, normalise_url

MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "db" / "migrations"


class SchemaNotCurrent(RuntimeError):
    """The database is not at the migrations' head revision."""


def alembic_config(url: str) -> Config:
    if not (MIGRATIONS_DIR / "env.py").exists():
        raise RuntimeError(f"migrations not found at {MIGRATIONS_DIR}")
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.set_main_option("sqlalchemy.url", normalise_url(url).replace("%", "%%"))
    return cfg


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config("sqlite:///unused.sqlite")).get_current_head()
    assert head is not None
    return head


def _run(url: str, step: Callable[[Config, str], None], revision: str) -> None:
    """One Alembic command on the database at `url`, in one transaction of a fresh engine."""
    engine = create_db_engine(url)
    try:
        with engine.begin() as conn:
            cfg = alembic_config(url)
            cfg.attributes["connection"] = conn
            step(cfg, revision)
    finally:
        engine.dispose()


def upgrade(url: str, revision: str = "head") -> None:
    """Bring the database at `url` up to `revision` (creating the schema in an empty database)."""
    _run(url, command.upgrade, revision)


def downgrade(url: str, revision: str) -> None:
    _run(url, command.downgrade, revision)


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()


def ensure_current(engine: Engine) -> None:
    """Refuse to run against a database the migrations have not brought to head."""
    current, head = current_revision(engine), head_revision()
    if current != head:
        raise SchemaNotCurrent(
            f"database schema is at revision {current or 'none (empty)'}, expected {head}; "
            "run `catgait db upgrade --db URL`"
        )
