"""The ``trackdeg`` command line.

Each area registers its commands on :data:`app` from its own module (``cli_*.py``), imported
at the bottom of this file. Bad input exits with code 2 and one clear message.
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

from trackdeg.runtime import tune_allocator  # noqa: E402

# this process is the trackdeg command: the solver's numpy temporaries stay on the heap (runtime.py)
tune_allocator()

app = typer.Typer(
    name="trackdeg",
    help="Ballast degradation hotspots from the Sadri, Lu & Steenbergen (2019) track model.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

EXIT_BAD_INPUT = 2


def fail(message: str, code: int = EXIT_BAD_INPUT) -> typer.Exit:
    """Print ``message`` to stderr and return the Exit to raise (``raise fail(...)``)."""
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(code)


# Command modules register themselves on ``app`` (import order = help order).
from trackdeg import cli_solver  # noqa: E402,F401
from trackdeg import cli_ingest  # noqa: E402,F401
from trackdeg import cli_store  # noqa: E402,F401
from trackdeg import cli_study  # noqa: E402,F401
from trackdeg import cli_replay  # noqa: E402,F401
from trackdeg import cli_run  # noqa: E402,F401
