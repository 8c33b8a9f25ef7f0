"""The exceptions of the hotspot store (all :class:`trackdeg.errors.TrackdegError`).

No message carries a password: every URL in a message goes through
:func:`trackdeg.io.settings.mask_url`.
"""

from __future__ import annotations

from trackdeg.errors import TrackdegError


class StoreError(TrackdegError):
    """Base class of the store's errors."""


class StoreURLError(StoreError, ValueError):
    """The database URL cannot be parsed or names a database kind (dialect or driver) that is
    not installed."""


class StoreConnectionError(StoreError):
    """The database named by the URL cannot be reached or opened (server down, wrong host or
    credentials, SQLite folder missing)."""


class StoreSchemaError(StoreError):
    """The database has no trackdeg schema yet, or an older one than this version reads;
    ``trackdeg db upgrade`` fixes both."""


class StoreInputError(StoreError, ValueError):
    """The data given to :func:`trackdeg.store.write_run` is inconsistent: an evaluation of an
    unknown hotspot, a hotspot on a track without summary, a duplicate key, a hotspot without
    evaluations."""


class RunNotFoundError(StoreError, LookupError):
    """No complete run matches the requested run id or run key."""
