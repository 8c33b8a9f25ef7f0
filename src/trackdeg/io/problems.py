"""The collector of the problems found while reading an input file.

A reader records every finding (error or warning, located by file, row and column) in a
:class:`ProblemLog` and, once the whole file is read, raises one
:class:`trackdeg.errors.InputError` with *all* the errors of the files read
(``InputError.from_logs(log)``), so a user fixes an export in one go rather than one complaint at
a time. :class:`~trackdeg.errors.Problem`, :class:`~trackdeg.errors.InputError` and
:class:`~trackdeg.errors.SectionError` live in :mod:`trackdeg.errors` (the one exceptions
module); they are re-exported here for the old path ``trackdeg.ingest_errors``.

Row numbering: see :class:`trackdeg.errors.Problem` (header = row 1, first data row = row 2, for
CSV and Parquet alike).
"""

from __future__ import annotations

from trackdeg.errors import MAX_SHOWN, InputError, Problem, SectionError, Severity, format_problems

__all__ = [
    "MAX_SHOWN",
    "MAX_STORED",
    "InputError",
    "Problem",
    "ProblemLog",
    "SectionError",
    "Severity",
    "format_problems",
]

#: The most problems kept per file and severity (the count is always exact).
MAX_STORED = 1000


class ProblemLog:
    """Collects the problems of one file; counts all, keeps the first :data:`MAX_STORED`."""

    def __init__(self, file: str) -> None:
        self.file = file
        self.errors: list[Problem] = []
        self.warnings: list[Problem] = []
        self.error_count = 0
        self.warning_count = 0

    def add_error(self, row: int | None, column: str | None, message: str, count: int = 1) -> None:
        """Record an error (``count`` > 1: the same error on further rows, counted only)."""
        if len(self.errors) < MAX_STORED:
            self.errors.append(Problem(self.file, row, column, message, "error"))
        self.error_count += count

    def add_warning(self, row: int | None, column: str | None, message: str, count: int = 1) -> None:
        """Record a warning (suspect but usable)."""
        if len(self.warnings) < MAX_STORED:
            self.warnings.append(Problem(self.file, row, column, message, "warning"))
        self.warning_count += count

    @property
    def ok(self) -> bool:
        """True if no error was recorded."""
        return self.error_count == 0
