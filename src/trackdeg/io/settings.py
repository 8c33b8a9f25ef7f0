"""The one place trackdeg reads its configuration from the environment.

Every setting is a field of :class:`Settings`, read from ``TRACKDEG_<FIELD>`` environment
variables (``TRACKDEG_DB_URL``, ``TRACKDEG_OUT_DIR``, ...). No other module reads
``os.environ`` for these; they call :func:`get_settings` (or :func:`resolve_db_url` for the
database URL, where a command-line ``--db`` wins).

:func:`mask_url` renders a database URL with its password hidden; use it for every URL that
goes into a log line or an error message. :func:`url_has_password` tells whether a URL must not
go where it would be stored in clear (a Prefect flow parameter).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from trackdeg.errors import SettingsError
from trackdeg.network.campaigns import DEFAULT_PLAN_J_PER_YEAR, DEFAULT_UNCHANGED_BAND, DEFAULT_URGENT_J_PER_YEAR

#: The embedded default store: a SQLite file in the working directory, no server needed.
DEFAULT_DB_URL = "sqlite:///trackdeg.db"

#: What :func:`mask_url` puts in place of a password.
PASSWORD_MASK = "***"

# user:password@ in a URL that SQLAlchemy cannot parse (fallback of mask_url).
_USERINFO_PASSWORD = re.compile(r"(?P<head>//[^/:@]*):(?P<password>[^@/]*)@")


class Settings(BaseSettings):
    """trackdeg's settings, each from ``TRACKDEG_<NAME>`` (case-insensitive) or its default.

    Attributes
    ----------
    db_url : str
        SQLAlchemy URL of the hotspot store, e.g. ``sqlite:///trackdeg.db`` (default) or
        ``postgresql+psycopg://user:password@host:5432/trackdeg``.
    out_dir : Path
        Folder for reports and recordings [default ``out``].
    dask_address : str or None
        Address of a Dask scheduler (``tcp://host:8786``); ``None`` runs locally.
    db_busy_timeout_s : float
        How long a SQLite writer waits for another writer's lock [s].
    db_connect_timeout_s : int
        How long to wait for a PostgreSQL server to answer [s].
    test_pg_url : str or None
        PostgreSQL server URL for the store tests and benchmark (``TRACKDEG_TEST_PG_URL``).
    urgent_j_per_year, plan_j_per_year : float
        Score thresholds of the work list's priority bands ``urgent`` and ``plan`` [J/yr]
        (``TRACKDEG_URGENT_J_PER_YEAR``, ``TRACKDEG_PLAN_J_PER_YEAR``; docs/WORKLIST.md).
    unchanged_band : float
        Relative score change within which a hotspot is ``unchanged`` between campaigns [-]
        (``TRACKDEG_UNCHANGED_BAND``).
    """

    model_config = SettingsConfigDict(env_prefix="TRACKDEG_", extra="ignore")

    db_url: str = DEFAULT_DB_URL
    out_dir: Path = Path("out")
    dask_address: str | None = None
    db_busy_timeout_s: float = 30.0
    db_connect_timeout_s: int = 10
    test_pg_url: str | None = None
    urgent_j_per_year: Annotated[float, Field(ge=0, allow_inf_nan=False)] = DEFAULT_URGENT_J_PER_YEAR
    plan_j_per_year: Annotated[float, Field(ge=0, allow_inf_nan=False)] = DEFAULT_PLAN_J_PER_YEAR
    unchanged_band: Annotated[float, Field(ge=0, allow_inf_nan=False)] = DEFAULT_UNCHANGED_BAND


def get_settings() -> Settings:
    """The settings as the environment gives them now (read afresh on every call).

    Raises
    ------
    trackdeg.errors.SettingsError
        A ``TRACKDEG_*`` variable holds a value its setting cannot take (named, with its value).
    """
    from pydantic import ValidationError

    try:
        return Settings()
    except ValidationError as err:
        problems = []
        for e in err.errors():
            name = "TRACKDEG_" + "_".join(str(part) for part in e["loc"]).upper()
            problems.append(f"{name}={e.get('input')!r}: {e['msg']}")
        raise SettingsError("; ".join(problems)) from None


def resolve_db_url(cli_value: str | None = None) -> str:
    """The store URL: ``cli_value`` (``--db``) if given, else ``TRACKDEG_DB_URL``, else
    :data:`DEFAULT_DB_URL`."""
    if cli_value:
        return cli_value
    return get_settings().db_url


def url_has_password(url: object) -> bool:
    """True if the database URL ``url`` (a string or :class:`sqlalchemy.engine.URL`) carries a
    password: ``scheme://user:password@host/db`` or a ``password=`` query argument (libpq
    accepts both). A string SQLAlchemy cannot parse counts when it has a ``user:...@`` part."""
    from sqlalchemy.engine import URL, make_url
    from sqlalchemy.exc import ArgumentError

    if url is None:
        return False
    try:
        parsed = url if isinstance(url, URL) else make_url(str(url))
    except (ArgumentError, ValueError):
        return _USERINFO_PASSWORD.search(str(url)) is not None or "password=" in str(url).lower()
    return bool(parsed.password) or any(k.lower() == "password" for k in parsed.query)


def mask_url(url: object) -> str:
    """``url`` (a string or :class:`sqlalchemy.engine.URL`) as text with its password replaced
    by ``***``; safe for logs and error messages, also for strings that are not valid URLs."""
    from sqlalchemy.engine import URL, make_url
    from sqlalchemy.exc import ArgumentError

    if isinstance(url, URL):
        return url.render_as_string(hide_password=True)
    text = str(url)
    try:
        parsed = make_url(text)
    except (ArgumentError, ValueError):
        return _USERINFO_PASSWORD.sub(rf"\g<head>:{PASSWORD_MASK}@", text)
    return parsed.render_as_string(hide_password=True)
