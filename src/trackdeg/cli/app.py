"""The ``trackdeg`` command line.

The Typer application and the exit helper; each command group registers its commands on
:data:`app` from its own module of :mod:`trackdeg.cli`, which imports them in help order. Bad
input exits with code 2 and one clear message.
"""

from __future__ import annotations

import os

# One BLAS thread unless the user chose otherwise: two OpenBLAS threads were measured
# 10-20x slower than one on a 2-core machine for this model's many small solves.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
os.environ.setdefault("DO_NOT_TRACK", "1")

import typer  # noqa: E402

from trackdeg.pipeline.executors import tune_allocator  # noqa: E402

# this process is the trackdeg command: the solver's numpy temporaries stay on the heap (executors.py)
tune_allocator()

app = typer.Typer(
    name="trackdeg",
    help="Ballast degradation hotspots from the Sadri, Lu & Steenbergen (2019) track model.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # click's plain help: typer's rich help labels every flag "<bool>" (typer 0.29)
    rich_markup_mode=None,
)

EXIT_BAD_INPUT = 2


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print ``message`` to stderr and return the Exit to raise (``raise fail(...)``)."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


def _print_version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        from trackdeg.core import SOLVER_VERSION

        try:
            installed = version("trackdeg")
        except PackageNotFoundError:  # a source tree on sys.path, not installed
            installed = "unknown (not installed)"
        typer.echo(f"trackdeg {installed} (solver {SOLVER_VERSION})")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: bool = typer.Option(False, "--version", callback=_print_version, is_eager=True,
                                 help="Print the version and exit."),
) -> None:
    """Ballast degradation hotspots from the Sadri, Lu & Steenbergen (2019) track model."""
