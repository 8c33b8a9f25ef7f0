"""Checks of a run's targets before any work: the store and the output folder.

A run that would fail at its end — a store that cannot be reached or written, an output folder
that is a file — fails at its start instead, with one clear message (a
:class:`~trackdeg.errors.StoreError` or :class:`~trackdeg.errors.OutputDirError`; the CLI exits
with code 2), before the files are read or a solve runs. The checks read, they do not write:
the store's schema is not created or upgraded here (that stays the store write's first step,
in its own transaction) and the output folder is not created
(:func:`trackdeg.pipeline.outdir.check_out_dir`), so a run that then fails on bad input leaves
both exactly as they were.

:func:`check_store`:

- the URL parses and names a supported database (:func:`trackdeg.store.engine.parse_url`);
- SQLite, a file that does not exist yet: its folder exists and is writable (the store write
  creates the file); a file that exists: it and its folder are writable, and it opens as a
  SQLite database that is no other program's (:func:`trackdeg.store.engine.open_connection`,
  :func:`trackdeg.store.migrate.require_not_foreign`);
- PostgreSQL: the server answers and the database opens (within
  ``TRACKDEG_DB_CONNECT_TIMEOUT_S``), it is not read-only (a standby, or
  ``default_transaction_read_only``), and the user may create tables in its schema (needed to
  upgrade it) or, with the schema current, insert runs;
- the schema is one this trackdeg knows (not written by a newer version).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from trackdeg.errors import StoreConnectionError, StoreSchemaError
from trackdeg.io.settings import mask_url, resolve_db_url
from trackdeg.pipeline.outdir import check_out_dir

if TYPE_CHECKING:
    from sqlalchemy.engine import Connection


def _check_sqlite_file(path: Path, shown: str) -> bool:
    """False for a file still to be created (its folder checked), True for one to open."""
    path = path.expanduser().absolute()
    if not path.exists():
        folder = path.parent
        if not folder.is_dir():
            raise StoreConnectionError(f"cannot create the store {shown}: folder {folder} does not exist")
        if not os.access(folder, os.W_OK | os.X_OK):
            raise StoreConnectionError(f"cannot create the store {shown}: folder {folder} is not writable")
        return False
    if path.is_file() and not (os.access(path, os.R_OK | os.W_OK) and os.access(path.parent, os.W_OK | os.X_OK)):
        raise StoreConnectionError(f"the store {shown} is not writable (the file and its folder must be)")
    return True


def _check_postgresql(connection: Connection, shown: str, current: str | None, head: str) -> None:
    from sqlalchemy import text

    from trackdeg.store.models import Run

    if connection.execute(text("SELECT pg_is_in_recovery()")).scalar():
        raise StoreConnectionError(f"the store {shown} is a read-only standby server")
    if str(connection.execute(text("SHOW default_transaction_read_only")).scalar()).lower() == "on":
        raise StoreConnectionError(f"the store {shown} is read-only (default_transaction_read_only = on)")
    if current != head:
        if not connection.execute(text("SELECT has_schema_privilege(current_schema(), 'CREATE')")).scalar():
            raise StoreSchemaError(f"the store {shown} needs its schema {'created' if current is None else 'upgraded'}"
                                   f" (to {head}) and this user may not create tables in it")
    elif not connection.execute(text("SELECT has_table_privilege(:t, 'INSERT')"), {"t": Run.__tablename__}).scalar():
        raise StoreConnectionError(f"the store {shown}: this user may not insert into {Run.__tablename__}")


def check_store(url: str | None) -> None:
    """Raise the store error a write to ``url`` would raise, without writing (see the module
    docstring). ``None``: the configured store (:func:`trackdeg.io.settings.resolve_db_url`).

    Raises
    ------
    trackdeg.errors.StoreURLError, trackdeg.errors.StoreConnectionError, trackdeg.errors.StoreSchemaError
    """
    from trackdeg.store.engine import create_store_engine, is_memory_sqlite, open_connection, parse_url
    from trackdeg.store.migrate import current_revision, head_revision, known_revisions, require_not_foreign

    parsed = parse_url(resolve_db_url(url))
    shown = mask_url(parsed)
    backend = parsed.get_backend_name()
    if backend == "sqlite" and not is_memory_sqlite(parsed) and not _check_sqlite_file(Path(str(parsed.database)),
                                                                                      shown):
        return  # a new SQLite file in a writable folder: the store write creates it
    with open_connection(create_store_engine(parsed)) as connection:
        current = current_revision(connection)
        if current is not None and current not in known_revisions():
            raise StoreSchemaError(f"the store {shown} is at schema revision {current!r}, which this trackdeg does "
                                   "not know (written by a newer version?)")
        require_not_foreign(connection, current)
        if backend == "postgresql":
            _check_postgresql(connection, shown, current, head_revision())
        connection.rollback()


def check_run_targets(db_url: str | None, out_dir: str | os.PathLike[str] | None) -> None:
    """:func:`check_store` of ``db_url`` and, unless ``out_dir`` is None (no recordings),
    :func:`trackdeg.pipeline.outdir.check_out_dir`: what :func:`trackdeg.pipeline.orchestrator.evaluate_network`
    runs first."""
    if out_dir is not None:
        check_out_dir(out_dir)
    check_store(db_url)
