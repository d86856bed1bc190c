"""Engine creation for the two supported stores: SQLite (embedded, WAL) and PostgreSQL (psycopg 3).

SQLite gets WAL (readers never block the writer, so the dashboard can read while the runner
commits), a busy timeout (concurrent writers wait instead of failing) and synchronous=NORMAL (a
commit survives a process SIGKILL; only an OS crash can drop the last transactions, which the
at-least-once evaluation contract tolerates). PostgreSQL URLs are normalised to psycopg 3. Both
write JSON columns with `dumps_json`.
"""

from __future__ import annotations

import json
import threading
from typing import Any

import orjson
from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

SQLITE_BUSY_TIMEOUT_MS = 30_000

_lock = threading.Lock()
_engines: dict[str, Engine] = {}


def normalise_url(url: str) -> str:
    """`postgres://` and `postgresql://` become `postgresql+psycopg://`; other URLs pass unchanged."""
    for prefix in ("postgres://", "postgresql://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix) :]
    return url


def _sqlite_on_connect(dbapi_connection: Any, _record: Any) -> None:
    cur = dbapi_connection.cursor()
    cur.execute(f"PRAGMA busy_timeout = {SQLITE_BUSY_TIMEOUT_MS}")
    cur.execute("PRAGMA journal_mode = WAL")
    cur.execute("PRAGMA synchronous = NORMAL")
    cur.execute("PRAGMA foreign_keys = ON")
    cur.close()


def dumps_json(value: Any) -> str:
    """A JSON column's text: orjson's (compact, the same values as `json.dumps` parsed back).

    Every result's metrics are written as JSON (a cpg-gru result's hold a speed trace of hundreds of
    floats): `json.dumps` took ~70 µs of the coordinator per result, orjson ~5 µs. What orjson does
    not take (ints past 64 bits, float subclasses) goes to `json.dumps`, which takes them as before."""
    try:
        return orjson.dumps(value, option=orjson.OPT_NON_STR_KEYS).decode()
    except TypeError:
        return json.dumps(value)


def create_db_engine(url: str, **kwargs: Any) -> Engine:
    """A new engine for `url` with the per-dialect settings above."""
    url = normalise_url(url)
    parsed = make_url(url)
    kwargs.setdefault("json_serializer", dumps_json)
    if parsed.get_backend_name() == "sqlite":
        if parsed.database in (None, "", ":memory:"):
            raise ValueError("in-memory SQLite cannot be shared by runner and API; use a file")
        kwargs.setdefault("connect_args", {"timeout": SQLITE_BUSY_TIMEOUT_MS / 1000, "check_same_thread": False})
        engine = create_engine(url, **kwargs)
        event.listen(engine, "connect", _sqlite_on_connect)
        return engine
    if parsed.get_backend_name() == "postgresql":
        kwargs.setdefault("pool_pre_ping", True)
        return create_engine(url, **kwargs)
    raise ValueError(f"unsupported database URL {parsed.render_as_string(hide_password=True)!r}")


def get_engine(url: str) -> Engine:
    """The process-wide engine for `url` (created once; engines are thread-safe pools)."""
    url = normalise_url(url)
    with _lock:
        engine = _engines.get(url)
        if engine is None:
            engine = _engines[url] = create_db_engine(url)
        return engine


def session_factory(engine: Engine) -> sessionmaker[Session]:
    """Sessions that keep loaded rows usable after commit (repository functions commit themselves)."""
    return sessionmaker(bind=engine, expire_on_commit=False)


def dispose_engines() -> None:
    with _lock:
        for engine in _engines.values():
            engine.dispose()
        _engines.clear()
