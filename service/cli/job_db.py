"""Opening a job's database for a CLI read (reports, figures): the database must already exist, at the
schema this catgait reads (a read never migrates: that is `catgait db upgrade`, the user's decision)."""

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
    from sqlalchemy.exc import SQLAlchemyError

    from service.storage.engine import get_engine
    from service.storage.migrate import SchemaNotCurrent, ensure_current

    try:
        ensure_current(get_engine(db_url))
    except SchemaNotCurrent as exc:
        raise CLIError(f"--db: {exc}") from None
    except SQLAlchemyError as exc:
        raise CLIError(f"--db: cannot open {url.render_as_string(hide_password=True)}: "
                       f"{str(exc).splitlines()[0]}") from None
    return db_url
