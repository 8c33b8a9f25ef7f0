"""Schema migrations, run in-process through Alembic's API.

The migration scripts ship inside the package (``trackdeg/migrations``); the Alembic
:class:`~alembic.config.Config` is built here with ``script_location`` set programmatically,
so no ``alembic.ini`` is needed. Every upgrade runs in one transaction; on PostgreSQL it first
takes a transaction-level advisory lock, so concurrent upgrades (two pipelines starting at
once on an empty database) run one after the other and the second finds nothing to do.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import inspect, text
from sqlalchemy.engine import URL, Connection

from trackdeg.errors import StoreFileError, StoreSchemaError
from trackdeg.io.settings import mask_url
from trackdeg.store.engine import create_store_engine, open_connection
from trackdeg.store.models import Base

#: Key of the PostgreSQL advisory lock held while migrating (any constant 64-bit integer).
MIGRATION_LOCK_KEY = 0x7472_6B64_6567  # "trkdeg"

MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"


def alembic_config(connection: Connection | None = None) -> Config:
    """An Alembic config for the packaged migrations, bound to ``connection``."""
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS_DIR))
    config.attributes["connection"] = connection
    return config


@cache
def head_revision() -> str:
    """The newest revision shipped with this version of trackdeg."""
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    if head is None:  # pragma: no cover - the package always ships revisions
        raise StoreSchemaError(f"no migrations found in {MIGRATIONS_DIR}")
    return head


@cache
def known_revisions() -> frozenset[str]:
    """Every revision shipped with this version of trackdeg."""
    script = ScriptDirectory.from_config(alembic_config())
    return frozenset(rev.revision for rev in script.walk_revisions())


def current_revision(connection: Connection) -> str | None:
    """The revision the database at ``connection`` is at (``None``: no trackdeg schema)."""
    return MigrationContext.configure(connection).get_current_revision()


def require_not_foreign(connection: Connection, current: str | None) -> None:
    """:class:`~trackdeg.errors.StoreFileError` if ``connection`` is a SQLite file of another
    program: no trackdeg schema (``current`` is ``None``) but tables that are not trackdeg's.
    trackdeg never adds its tables to such a file. (A PostgreSQL database may be shared with
    other applications: not checked there.)"""
    if current is not None or connection.dialect.name != "sqlite":
        return
    ours = {*Base.metadata.tables, "alembic_version"}
    foreign = sorted(set(inspect(connection).get_table_names()) - ours)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise StoreFileError(
            str(connection.engine.url.database),
            f"a SQLite database of another program (tables {shown}; no trackdeg schema); "
            "give a new file name (trackdeg creates it) or the file of an existing store",
        )


def migrate_connection(connection: Connection, revision: str = "head") -> str | None:
    """Upgrade the database of ``connection`` to ``revision`` in one committed transaction,
    unless it is there already; returns the revision it is at afterwards.
    :class:`~trackdeg.errors.StoreFileError` for a SQLite file of another program
    (:func:`require_not_foreign`)."""
    with connection.begin():
        if connection.dialect.name == "postgresql":
            connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
        target = head_revision() if revision == "head" else revision
        current = current_revision(connection)
        require_not_foreign(connection, current)
        if current is not None and current not in known_revisions():
            raise StoreSchemaError(
                f"database {mask_url(connection.engine.url)} is at schema revision {current!r}, "
                f"which this trackdeg does not know (written by a newer version?); "
                f"known revisions: {', '.join(sorted(known_revisions()))}"
            )
        if current != target:
            command.upgrade(alembic_config(connection), revision)
        return current_revision(connection)


def upgrade(url: str | URL | None, revision: str = "head") -> str | None:
    """Upgrade the store at ``url`` to ``revision`` (default: the newest); returns the revision
    the database is at afterwards. Creates the schema in an empty database."""
    with open_connection(create_store_engine(url, write=True)) as connection:
        return migrate_connection(connection, revision)


def downgrade(url: str | URL | None, revision: str = "base") -> str | None:
    """Downgrade the store at ``url`` to ``revision`` (default ``base``: drops every table and
    the view, with their data); returns the revision afterwards."""
    with open_connection(create_store_engine(url, write=True)) as connection:
        with connection.begin():
            if connection.dialect.name == "postgresql":
                connection.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
            command.downgrade(alembic_config(connection), revision)
        return current_revision(connection)


def require_current_schema(connection: Connection) -> None:
    """:class:`StoreSchemaError` unless the database is at :func:`head_revision`."""
    current = current_revision(connection)
    head = head_revision()
    if current == head:
        return
    require_not_foreign(connection, current)
    where = mask_url(connection.engine.url)
    if current is None:
        problem = "has no trackdeg schema"
    else:
        problem = f"is at schema revision {current}, this trackdeg reads {head}"
    raise StoreSchemaError(f"database {where} {problem}; run `trackdeg db upgrade --db URL`")

