"""The benchmarks' tests use the service tests' fresh-PostgreSQL fixture."""

from tests.service.conftest import _drop_pg_template, pg_db_url  # noqa: F401
