"""The ``trackdeg`` command line: one module per command group.

:mod:`trackdeg.cli.app` holds the Typer application and :func:`~trackdeg.cli.app.fail`; each
command module below imports them and registers its commands; this package imports the command
modules (import order = help order), so nothing imports this package back: no circle.
Every command keeps its heavy imports (pandas, the store, Prefect) inside the command, so the
solver commands run on a solver-only install.
"""

from trackdeg.cli.app import EXIT_BAD_INPUT, app, fail
from trackdeg.cli import solver, ingest, store, study, replay, run  # noqa: F401  (registers the commands)

__all__ = ["EXIT_BAD_INPUT", "app", "fail"]
