"""The ``trackdeg`` command line: one module per command group.

:mod:`trackdeg.cli.app` holds the Typer application and :func:`~trackdeg.cli.app.fail`; each
command module below imports them and registers its commands; this package imports the command
modules (import order = help order), so nothing imports this package back: no circle.
Every command keeps its heavy imports (pandas, the store, Prefect) inside the command, so the
solver commands run on a solver-only install.
"""

from trackdeg.cli.app import EXIT_BAD_INPUT, app, fail
from trackdeg.cli import solver, ingest, store, worklist, study, replay, run, deploy  # noqa: F401  (registers the commands)

__all__ = ["EXIT_BAD_INPUT", "EXTRA_OF_PACKAGE", "app", "fail", "main"]

#: The install extra that brings each package a command may need (``pip install 'trackdeg[...]'``).
EXTRA_OF_PACKAGE = {
    "pandas": "studies", "matplotlib": "studies",
    "pyarrow": "service", "sqlalchemy": "service", "alembic": "service", "psycopg": "service",
    "prefect": "service", "prefect_dask": "service", "distributed": "service", "dask": "service",
    "mcap": "service", "rerun": "service", "pydantic_settings": "service",
}


def main() -> None:
    """The ``trackdeg`` console script: :data:`app`, with one clear message (exit 2) instead of a
    traceback when a command needs a package of an extra that this install lacks (the solver
    alone is ``pip install trackdeg``) or a ``TRACKDEG_*`` variable holds a value its setting
    cannot take (:class:`~trackdeg.errors.SettingsError`)."""
    from trackdeg.errors import SettingsError

    try:
        app()
    except SettingsError as err:  # a TRACKDEG_* variable, read wherever a command needs it
        raise SystemExit(fail(str(err)).exit_code) from None
    except ModuleNotFoundError as err:
        top = (err.name or "").split(".")[0]
        extra = EXTRA_OF_PACKAGE.get(top)
        if extra is None:
            raise
        raise SystemExit(fail(f"this command needs {top}, which comes with the {extra} extra: "
                              f"pip install 'trackdeg[{extra}]'").exit_code) from None
