"""Fixtures: a fresh, migrated database per test on SQLite (temp file) and on PostgreSQL.

PostgreSQL tests create a uniquely named database on 127.0.0.1:5432 (from a migrated template made
once per session, so each test costs one CREATE DATABASE ... TEMPLATE) and drop it afterwards. They
are skipped only when the server is unreachable.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterator

import pytest

PG_HOST = os.environ.get("CATGAIT_TEST_PG_HOST", "127.0.0.1")
PG_PORT = int(os.environ.get("CATGAIT_TEST_PG_PORT", "5432"))
PG_USER = os.environ.get("CATGAIT_TEST_PG_USER", "")
PG_ADMIN_DB = os.environ.get("CATGAIT_TEST_PG_DB", "test")


def _pg_user() -> str:
    if PG_USER:
        return PG_USER
    import getpass

    return getpass.getuser()


def _pg_url(dbname: str) -> str:
    return f"postgresql+psycopg://{_pg_user()}@{PG_HOST}:{PG_PORT}/{dbname}"


def _pg_admin():  # type: ignore[no-untyped-def]
    import psycopg

    return psycopg.connect(
        host=PG_HOST, port=PG_PORT, user=_pg_user(), dbname=PG_ADMIN_DB, autocommit=True, connect_timeout=3
    )


_pg_state: dict[str, object] = {}


def _pg_available() -> bool:
    if "ok" not in _pg_state:
        try:
            _pg_admin().close()
            _pg_state["ok"] = True
        except Exception as exc:  # noqa: BLE001
            _pg_state["ok"] = False
            _pg_state["why"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return bool(_pg_state["ok"])


def _drop(name: str) -> None:
    with _pg_admin() as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def create_pg_database(*, migrated: bool) -> str:
    """A new empty (or migrated-to-head) PostgreSQL database; returns its name."""
    from service.storage.migrate import upgrade

    if migrated and "template" not in _pg_state:
        tmpl = f"catgait_tmpl_{uuid.uuid4().hex[:10]}"
        with _pg_admin() as conn:
            conn.execute(f'CREATE DATABASE "{tmpl}"')
        upgrade(_pg_url(tmpl))
        from service.storage.engine import dispose_engines

        dispose_engines()
        _pg_state["template"] = tmpl
    name = f"catgait_test_{uuid.uuid4().hex[:12]}"
    with _pg_admin() as conn:
        if migrated:
            conn.execute(f'CREATE DATABASE "{name}" TEMPLATE "{_pg_state["template"]}"')
        else:
            conn.execute(f'CREATE DATABASE "{name}"')
    return name


@pytest.fixture(scope="session", autouse=True)
def _drop_pg_template() -> Iterator[None]:
    yield
    tmpl = _pg_state.get("template")
    if tmpl:
        _drop(str(tmpl))


def _make_db(request: pytest.FixtureRequest, tmp_path, migrated: bool) -> Iterator[str]:  # type: ignore[no-untyped-def]
    from service.storage.engine import dispose_engines
    from service.storage.migrate import upgrade

    if request.param == "sqlite":
        url = f"sqlite:///{tmp_path / 'catgait.sqlite'}"
        if migrated:
            upgrade(url)
        yield url
        dispose_engines()
        return
    if not _pg_available():
        pytest.skip(f"PostgreSQL at {PG_HOST}:{PG_PORT} unreachable: {_pg_state.get('why')}")
    name = create_pg_database(migrated=migrated)
    try:
        yield _pg_url(name)
    finally:
        dispose_engines()
        _drop(name)


BACKENDS = [
    pytest.param("sqlite", id="sqlite"),
    pytest.param("postgresql", id="postgresql", marks=pytest.mark.postgres),
]


@pytest.fixture(params=BACKENDS)
def db_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:  # type: ignore[no-untyped-def]
    """URL of a fresh database migrated to head."""
    yield from _make_db(request, tmp_path, migrated=True)


@pytest.fixture(params=BACKENDS[1:])
def pg_db_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:  # type: ignore[no-untyped-def]
    """URL of a fresh PostgreSQL database migrated to head (the multi-coordinator store)."""
    yield from _make_db(request, tmp_path, migrated=True)


@pytest.fixture(params=BACKENDS)
def blank_db_url(request: pytest.FixtureRequest, tmp_path) -> Iterator[str]:  # type: ignore[no-untyped-def]
    """URL of a fresh, empty database (for migration tests)."""
    yield from _make_db(request, tmp_path, migrated=False)


@pytest.fixture
def sessions(db_url: str):  # type: ignore[no-untyped-def]
    from service.storage.engine import get_engine, session_factory

    return session_factory(get_engine(db_url))
