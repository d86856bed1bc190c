"""The benchmarks' tests use the service tests' fresh-database fixtures."""

from tests.service.conftest import _drop_pg_template, db_url, pg_db_url  # noqa: F401
