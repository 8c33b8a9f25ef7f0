"""Shared test set-up.

- One BLAS thread, no telemetry, and a temporary PREFECT_HOME for the whole session (set
  before anything imports prefect).
- ``pg_url``: a fresh PostgreSQL database for this test session on the server named by
  ``TRACKDEG_TEST_PG_URL``; the tests that use it skip, saying why, where the variable is
  unset. With ``TRACKDEG_REQUIRE_PG=1`` (set by ``.ci/run``) such a skip fails the run.
"""

from __future__ import annotations

import os
import sys
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

_SESSION_TMP = Path(tempfile.mkdtemp(prefix="trackdeg-tests-"))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ["PREFECT_HOME"] = str(_SESSION_TMP / "prefect")
os.environ["PREFECT_LOCAL_STORAGE_PATH"] = str(_SESSION_TMP / "prefect" / "storage")
os.environ["PREFECT_SERVER_ANALYTICS_ENABLED"] = "false"
os.environ["DO_NOT_TRACK"] = "1"
os.environ["RERUN_ANALYTICS"] = "0"
os.environ.pop("TRACKDEG_DB_URL", None)

PG_ENV = "TRACKDEG_TEST_PG_URL"
PG_SKIP_REASON = f"PostgreSQL tests need {PG_ENV} (e.g. postgresql+psycopg://postgres@127.0.0.1:5432/test)"


@pytest.fixture(scope="session", autouse=True)
def _stop_prefect_temporary_server() -> Iterator[None]:
    """Stop Prefect's temporary server of this process once, at the end of the session, after it
    recorded this process's flow runs (:func:`trackdeg.cli.run.stop_temporary_server`), while
    pytest still captures its log. Once only: a module that stopped it made the next module's
    flows start another server, and Prefect's event and log workers, still bound to the stopped
    one, then spent up to 30 s per drain (and ~80 s at interpreter exit) failing to reach it."""
    yield
    if "prefect" in sys.modules:  # nothing to stop where no test imported Prefect
        from trackdeg.cli.run import stop_temporary_server

        stop_temporary_server()


@pytest.fixture(scope="session")
def session_tmp() -> Path:
    """A folder that lives for the whole test session."""
    return _SESSION_TMP


@pytest.fixture(scope="session")
def pg_url() -> Iterator[str]:
    """URL of a fresh PostgreSQL database, created for this test session and dropped after."""
    admin_url = os.environ.get(PG_ENV)
    if not admin_url:
        pytest.skip(PG_SKIP_REASON)
    import sqlalchemy as sa

    name = f"trackdeg_test_{uuid.uuid4().hex[:10]}"
    admin = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    url = sa.make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    try:
        yield url
    finally:
        with admin.connect() as conn:
            conn.execute(
                sa.text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                    "WHERE datname = :n AND pid <> pg_backend_pid()"
                ),
                {"n": name},
            )
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test that uses ``pg_url`` as ``postgres``."""
    for item in items:
        if "pg_url" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.postgres)


_pg_skips: list[str] = []


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]) -> Iterator[None]:
    outcome = yield
    report = outcome.get_result()
    if report.skipped and PG_SKIP_REASON in str(report.longrepr):
        _pg_skips.append(item.nodeid)


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if os.environ.get("TRACKDEG_REQUIRE_PG") == "1" and _pg_skips:
        tr = session.config.pluginmanager.get_plugin("terminalreporter")
        if tr is not None:
            tr.write_line(
                f"FAIL: {len(_pg_skips)} PostgreSQL test(s) skipped although TRACKDEG_REQUIRE_PG=1",
                red=True,
            )
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


@pytest.fixture(scope="session")
def pg_admin_url() -> str:
    """The PostgreSQL server URL of ``TRACKDEG_TEST_PG_URL`` itself, for tests that create (and
    drop) their own databases and roles; skips, counted like ``pg_url``, where it is unset."""
    admin_url = os.environ.get(PG_ENV)
    if not admin_url:
        pytest.skip(PG_SKIP_REASON)
    return admin_url
