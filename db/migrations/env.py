"""Alembic environment: the only way the catgait schema is created or changed.

Run through `catgait db upgrade [--db URL]` (service.storage.migrate), which passes either a live
connection or the URL in the config; plain `alembic -c ...` works too with `sqlalchemy.url` set.
"""

from __future__ import annotations

from alembic import context

from service.storage.engine import create_db_engine
from service.storage.models import Base

config = context.config
target_metadata = Base.metadata


def _run(connection) -> None:  # type: ignore[no-untyped-def]
    sqlite = connection.dialect.name == "sqlite"
    if sqlite:
        # SQLite's ALTER is a table copy whose last step drops the old table; with foreign keys on,
        # that drop cascades into every row referencing it (dropping a column of `jobs` would delete
        # every job's generations and evaluations). So migrations run with them off (the pragma takes
        # effect here, before the migration's first write opens SQLite's transaction) and the result
        # is checked before it is committed; the engine turns them on again for each new connection.
        connection.exec_driver_sql("PRAGMA foreign_keys = OFF")
    context.configure(
        connection=connection,
        target_metadata=target_metadata,
        render_as_batch=sqlite,  # SQLite ALTER goes through table copies
        compare_type=True,
    )
    with context.begin_transaction():
        context.run_migrations()
        if sqlite:
            broken = connection.exec_driver_sql("PRAGMA foreign_key_check").all()
            if broken:
                raise RuntimeError(f"migration left rows whose references are gone: {broken[:5]}")


def run_migrations_offline() -> None:
    context.configure(url=config.get_main_option("sqlalchemy.url"), target_metadata=target_metadata, literal_binds=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = create_db_engine(config.get_main_option("sqlalchemy.url"))
    try:
        with engine.connect() as conn:
            _run(conn)
            conn.commit()
    finally:
        engine.dispose()


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
