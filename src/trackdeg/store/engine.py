"""Engines and connections for the store, with password-free error messages.

SQLite connections get real transactions (``BEGIN IMMEDIATE`` for writers, so two writers
queue on the file lock instead of failing half-way), foreign keys on, and a busy timeout.
PostgreSQL connections get a connect timeout. No pooling: each store call opens one
connection and closes it.

Every connection is opened by :func:`open_connection`, so every caller (the read and write
API, the migrations, the CLI, the pipeline's store check) gets the same errors: a URL that
names an unsupported database or driver is a :class:`~trackdeg.errors.StoreURLError` (naming
the supported ones, :data:`SUPPORTED_DRIVERS`); a SQLite file that is no SQLite database (or
a damaged one, or a directory) a :class:`~trackdeg.errors.StoreFileError` naming the file;
a database that cannot be reached, or fails while in use (disk I/O error, lock timeout), a
:class:`~trackdeg.errors.StoreConnectionError`. No driver exception leaves this module.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from sqlalchemy import create_engine, event
from sqlalchemy.engine import URL, Connection, Engine, make_url
from sqlalchemy.exc import (
    ArgumentError,
    DatabaseError,
    DataError,
    DBAPIError,
    IntegrityError,
    NoSuchModuleError,
    OperationalError,
    ProgrammingError,
)
from sqlalchemy.pool import NullPool, StaticPool

from trackdeg.errors import StoreConnectionError, StoreFileError, StoreSchemaError, StoreURLError
from trackdeg.io.settings import PASSWORD_MASK, get_settings, mask_url, resolve_db_url

#: Database kinds the store supports (SQLAlchemy backend names).
SUPPORTED_BACKENDS = ("sqlite", "postgresql")
#: The drivers (DBAPI modules) the store supports per backend, default first: synchronous ones
#: whose connect arguments the engine sets (``timeout`` for SQLite, ``connect_timeout`` for
#: PostgreSQL); async drivers (asyncpg, aiosqlite, psycopg_async) and others are refused.
SUPPORTED_DRIVERS: dict[str, tuple[str, ...]] = {"sqlite": ("pysqlite",), "postgresql": ("psycopg", "psycopg2")}
_URL_EXAMPLES = "sqlite:///trackdeg.db or postgresql+psycopg://user:password@host:5432/dbname"


def is_relative_sqlite_file(url: URL) -> bool:
    """Whether ``url`` is a SQLite file given by a relative path (it then depends on the
    working directory of whoever opens it; ``:memory:`` is no file)."""
    database = url.database or ""
    return url.get_backend_name() == "sqlite" and database not in ("", ":memory:") and not Path(database).is_absolute()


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
    driver = _driver_name(parsed)
    if driver not in SUPPORTED_DRIVERS[backend]:
        supported = ", ".join(f"{b}+{d}" for b in SUPPORTED_BACKENDS for d in SUPPORTED_DRIVERS[b])
        raise StoreURLError(
            f"unsupported driver {driver!r} in {mask_url(parsed)!r}: trackdeg's store needs a synchronous driver; "
            f"supported: {supported} (e.g. {_URL_EXAMPLES})"
        )
    return parsed


def _driver_name(url: URL) -> str:
    """The URL's driver: the one it names after ``+``, else the backend's default."""
    if "+" in url.drivername:
        return url.drivername.split("+", 1)[1]
    return SUPPORTED_DRIVERS[url.get_backend_name()][0]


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


def sqlite_path(url: URL) -> str | None:
    """The file of a SQLite URL (``None``: in memory, or not SQLite)."""
    if url.get_backend_name() != "sqlite" or is_memory_sqlite(url):
        return None
    return str(url.database)


def _not_a_database(err: BaseException) -> bool:
    """True if ``err`` says the SQLite file is no (intact) SQLite database."""
    text = str(getattr(err, "orig", None) or err).lower()
    return "not a database" in text or "malformed" in text or "encrypted" in text


def _file_error(err: BaseException, url: URL) -> StoreFileError:
    path = str(sqlite_path(url))
    if Path(path).is_dir():
        return StoreFileError(path, "it is a directory; give the path of a SQLite file (sqlite:///path/trackdeg.db)")
    reason = _reason(err, url)
    if "malformed" in reason.lower():
        return StoreFileError(path, f"a damaged SQLite database ({reason}); restore it from a backup or give a new "
                                    "file name (trackdeg creates it)")
    return StoreFileError(
        path,
        f"not a SQLite database ({reason}); give a new file name (trackdeg creates it) or the file of an "
        "existing store",
    )


def _probe_sqlite(connection: Connection) -> None:
    """Read the schema table of a SQLite file outside any transaction: SQLite opens any file
    lazily, so a file that is no SQLite database fails here, not half-way through a call."""
    raw = connection.connection.driver_connection
    if raw is None:  # pragma: no cover - a live pysqlite connection always has one
        return
    raw.execute("SELECT count(*) FROM sqlite_master").fetchone()


@contextmanager
def open_connection(engine: Engine) -> Iterator[Connection]:
    """A connection of ``engine``; the engine is disposed afterwards.

    Raises (password-free messages) :class:`StoreFileError` if a SQLite file is no SQLite
    database or a directory, :class:`StoreConnectionError` if the database cannot be reached
    or opened, or if it fails with an operational error while in use (disk I/O, lock timeout,
    server gone); constraint and programming errors pass unchanged.
    """
    url = engine.url
    sqlite_file = sqlite_path(url)
    try:
        try:
            connection = engine.connect()
            if sqlite_file is not None:
                _probe_sqlite(connection)
        except DBAPIError as err:
            if sqlite_file is not None and (_not_a_database(err) or Path(sqlite_file).is_dir()):
                raise _file_error(err, url) from None
            raise StoreConnectionError(f"cannot open database {mask_url(url)!r}: {_reason(err, url)}") from None
        except sqlite3.DatabaseError as err:  # the raw probe: the driver's own error
            connection.close()
            if _not_a_database(err) or Path(str(sqlite_file)).is_dir():
                raise _file_error(err, url) from None
            raise StoreConnectionError(f"cannot open database {mask_url(url)!r}: {_reason(err, url)}") from None
        with connection:
            try:
                yield connection
            except (OperationalError, DatabaseError) as err:
                if isinstance(err, IntegrityError | ProgrammingError | DataError):
                    raise
                if sqlite_file is not None and _not_a_database(err):
                    raise _file_error(err, url) from None
                raise StoreConnectionError(f"database {mask_url(url)!r} failed: {_reason(err, url)}") from None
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
