"""Opening a job's database for a CLI read (reports, figures): the database must already exist."""

from __future__ import annotations

from pathlib import Path

from service.cli import CLIError


def existing_db(db_url: str) -> str:
    """`db_url` if it names a database that exists; a read must never create an empty SQLite file."""
    from sqlalchemy.engine import make_url

    try:
        url = make_url(db_url)
    except Exception as exc:  # noqa: BLE001 - any unparsable URL: one line
        raise CLIError(f"--db: not a database URL: {db_url!r} ({exc})") from None
    if url.get_backend_name() == "sqlite":
        path = url.database or ""
        if not path or path == ":memory:" or not Path(path).is_file():
            raise CLIError(f"--db: no database at {path or '(empty path)'!s} (a report never creates one; "
                           "use --server, or the path of an existing catgait database)")
    return db_url
