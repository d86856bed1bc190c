"""`catgait db upgrade|current|downgrade`: the schema is created and changed only by migrations."""

from __future__ import annotations

import argparse

from service.cli import CLIError
from service.settings import Settings


def _url(args: argparse.Namespace) -> str:
    return args.db or Settings().db_url


def _upgrade(args: argparse.Namespace) -> int:
    from service.storage.migrate import upgrade

    try:
        upgrade(_url(args), args.revision)
    except Exception as exc:  # noqa: BLE001 - one line for the user
        raise CLIError(f"db upgrade failed: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    print(f"database at {args.revision}")
    return 0


def _downgrade(args: argparse.Namespace) -> int:
    from service.storage.migrate import downgrade

    try:
        downgrade(_url(args), args.revision)
    except Exception as exc:  # noqa: BLE001
        raise CLIError(f"db downgrade failed: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    print(f"database at {args.revision}")
    return 0


def _current(args: argparse.Namespace) -> int:
    from service.storage.engine import create_db_engine
    from service.storage.migrate import current_revision, head_revision

    engine = create_db_engine(_url(args))
    try:
        current = current_revision(engine)
    except Exception as exc:  # noqa: BLE001
        raise CLIError(f"cannot read the database: {type(exc).__name__}: {str(exc).splitlines()[0]}") from None
    finally:
        engine.dispose()
    head = head_revision()
    print(f"current {current or 'none'} head {head}" + ("" if current == head else " (run `catgait db upgrade`)"))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("db", help="database schema migrations (Alembic)")
    sub = p.add_subparsers(dest="db_command", metavar="ACTION", required=True)
    up = sub.add_parser("upgrade", help="create or upgrade the schema")
    up.add_argument("--db", help="database URL (default: CATGAIT_DB_URL or sqlite:///catgait.sqlite)")
    up.add_argument("--revision", default="head")
    up.set_defaults(func=_upgrade)
    down = sub.add_parser("downgrade", help="downgrade the schema to a revision")
    down.add_argument("revision")
    down.add_argument("--db")
    down.set_defaults(func=_downgrade)
    cur = sub.add_parser("current", help="show the schema revision")
    cur.add_argument("--db")
    cur.set_defaults(func=_current)
