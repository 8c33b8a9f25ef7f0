"""Alembic environment of the trackdeg store, run in-process by :mod:`trackdeg.store.migrate`.

There is no ``alembic.ini``: the caller passes an open SQLAlchemy connection in
``config.attributes["connection"]`` and the migrations run inside that connection's
transaction (both SQLite and PostgreSQL have transactional DDL, so a failed upgrade changes
nothing). On PostgreSQL the caller holds an advisory lock, so concurrent upgrades run one
after the other.
"""

from __future__ import annotations

from alembic import context

from trackdeg.store.models import Base

config = context.config
connection = config.attributes.get("connection")
if connection is None:
    raise RuntimeError(
        "trackdeg migrations run through trackdeg.store.migrate (trackdeg db upgrade), not the alembic command line"
    )

context.configure(
    connection=connection,
    target_metadata=Base.metadata,
    render_as_batch=connection.dialect.name == "sqlite",
    compare_type=True,
)
with context.begin_transaction():
    context.run_migrations()
