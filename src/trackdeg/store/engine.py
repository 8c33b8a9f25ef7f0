"""Engines and connections for the store, with password-free error messages.

SQLite connections get real transactions (``BEGIN IMMEDIATE`` for writers, so two writers
queue on the file lock instead of failing half-way), foreign keys on, and a busy timeout.
PostgreSQL connections get a connect timeout. No pooling: each store call opens one
connection and closes it.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import create_engine, event
from sqlalchemy.engine import URL, Connection, Engine, make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, NoSuchModuleError
from sqlalchemy.pool import NullPool, StaticPool

from trackdeg.errors import StoreConnectionError, StoreSchemaError, StoreURLError
from trackdeg.io.settings import PASSWORD_MASK, get_settings, mask_url, resolve_db_url

#: Database kinds the store supports (SQLAlchemy backend names).
SUPPORTED_BACKENDS = ("sqlite", "postgresql")
_URL_EXAMPLES = "sqlite:///trackdeg.db or postgresql+psycopg://user:password@host:5432/dbname"


def parse_url(url: str | URL | None) -> URL:
    """``url`` as a SQLAlchemy :class:`URL`; :class:`StoreURLError` if it is not one or names
    an unsupported database. ``None`` is the configured store (``TRACKDEG_DB_URL``, else
    ``sqlite:///trackdeg.db``; :func:`trackdeg.io.settings.resolve_db_url`)."""
    if url is None:
        url = resolve_db_url(None)
    try:
        parsed = make_url(url)
    except (ArgumentError, ValueError):
        # Not echoed: a string that is not a URL has no password we could mask.
        raise StoreURLError(
            f"the database URL is not a valid URL (expected dialect[+driver]://..., e.g. {_URL_EXAMPLES})"
        ) from None
    backend = parsed.get_backend_name()
    if backend not in SUPPORTED_BACKENDS:
        raise StoreURLError(
            f"unsupported database {backend!r} in {mask_url(parsed)!r}; "
            f"supported: {', '.join(SUPPORTED_BACKENDS)} (e.g. {_URL_EXAMPLES})"
        )
    return parsed


def is_memory_sqlite(url: URL) -> bool:
    """True for an in-memory SQLite URL (``sqlite://`` or ``sqlite:///:memory:``)."""
    return url.get_backend_name() == "sqlite" and url.database in (None, "", ":memory:")


def create_store_engine(url: str | URL | None, *, write: bool = False) -> Engine:
    """An :class:`Engine` for the store at ``url``; ``write=True`` makes SQLite transactions
    take the write lock at ``BEGIN`` (``BEGIN IMMEDIATE``)."""
    parsed = parse_url(url)
    settings = get_settings()
    kwargs: dict[str, Any] = {"poolclass": NullPool}
    if parsed.get_backend_name() == "sqlite":
        kwargs["connect_args"] = {"timeout": settings.db_busy_timeout_s}
        if is_memory_sqlite(parsed):
            kwargs["poolclass"] = StaticPool
            kwargs["connect_args"]["check_same_thread"] = False
    else:
        kwargs["connect_args"] = {"connect_timeout": settings.db_connect_timeout_s}
    try:
        engine = create_engine(parsed, **kwargs)
    except (ArgumentError, NoSuchModuleError, ImportError) as err:
        raise StoreURLError(f"cannot use database URL {mask_url(parsed)!r}: {_reason(err, parsed)}") from err
    if engine.dialect.name == "sqlite":
        _sqlite_transactions(engine, begin="BEGIN IMMEDIATE" if write else "BEGIN")
    return engine


def _sqlite_transactions(engine: Engine, begin: str) -> None:
    """Let SQLAlchemy, not the sqlite3 module, emit BEGIN (so DDL and reads are transactional
    too), and switch foreign keys on. See SQLAlchemy's "Serializable isolation / Savepoints /
    Transactional DDL" notes for pysqlite."""

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA foreign_keys = ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection: Connection) -> None:
        connection.exec_driver_sql(begin)


def _reason(err: BaseException, url: URL) -> str:
    """The first line of the driver's message, with the URL's password (if any) removed."""
    orig = getattr(err, "orig", None) or err
    lines = str(orig).strip().splitlines()
    text = lines[0] if lines else type(orig).__name__
    if url.password:
        text = text.replace(str(url.password), PASSWORD_MASK)
    return text


@contextmanager
def open_connection(engine: Engine) -> Iterator[Connection]:
    """A connection of ``engine``; :class:`StoreConnectionError` (password-free) if the
    database cannot be reached or opened. The engine is disposed afterwards."""
    try:
        try:
            connection = engine.connect()
        except DBAPIError as err:
            raise StoreConnectionError(
                f"cannot open database {mask_url(engine.url)!r}: {_reason(err, engine.url)}"
            ) from None
        with connection:
            yield connection
    finally:
        engine.dispose()


def require_existing_sqlite_file(url: URL) -> None:
    """For reading: :class:`StoreSchemaError` if ``url`` is a SQLite file that does not exist
    (SQLite would silently create an empty one)."""
    if url.get_backend_name() != "sqlite" or is_memory_sqlite(url):
        return
    path = Path(str(url.database))
    if not path.exists():
        raise StoreSchemaError(f"no store at {path} ({mask_url(url)}); write a run or run `trackdeg db upgrade` first")
