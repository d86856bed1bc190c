"""A throw-away database on the local PostgreSQL, migrated to head: what benchmarks run jobs against.

Each use gets its own uniquely named database, so runs never see each other's rows, and it is
dropped afterwards (FORCE: a benchmark may leave connections behind) unless asked to keep it.
"""

from __future__ import annotations

import contextlib
import getpass
import uuid
from collections.abc import Iterator


@contextlib.contextmanager
def scratch_postgres(prefix: str = "catgait_scratch", keep: bool = False,
                     host: str = "127.0.0.1", port: int = 5432) -> Iterator[str]:
    """Yield the SQLAlchemy URL of a fresh, migrated database; drop it on exit unless `keep`."""
    import psycopg

    from service.storage.engine import dispose_engines
    from service.storage.migrate import upgrade

    user = getpass.getuser()
    name = f"{prefix}_{uuid.uuid4().hex[:8]}"
    admin = dict(host=host, port=port, user=user, dbname="test", autocommit=True)
    with psycopg.connect(**admin, connect_timeout=3) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    url = f"postgresql+psycopg://{user}@{host}:{port}/{name}"
    try:
        upgrade(url)
        yield url
    finally:
        dispose_engines()
        if not keep:
            with psycopg.connect(**admin) as conn:
                conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
