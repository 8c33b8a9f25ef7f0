"""Problems found in input files, and the exception that carries them.

:class:`Problem` is one finding (error or warning) located by file, row and column;
:class:`InputError` is raised once per read with *all* the errors of the files read, so a
user fixes an export in one go rather than one complaint at a time.

Row numbering: ``row`` is the line number in the CSV file, header = line 1, so the first
data row is row 2 (what a text editor or spreadsheet shows). For Parquet the same numbering is
used (header counted as row 1, first record = row 2) so a CSV and a Parquet export of the same
table give the same numbers. ``row`` is ``None`` for problems of the whole file or column.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from trackdeg.errors import TrackdegError

Severity = Literal["error", "warning"]

#: The most problems named in an :class:`InputError` message; the rest are counted.
MAX_SHOWN = 50
#: The most problems kept per file and severity (the count is always exact).
MAX_STORED = 1000


@dataclass(frozen=True)
class Problem:
    """One error or warning in an input file.

    Attributes
    ----------
    file : str
        The file as given by the user.
    row : int or None
        Line number in the file (header = 1, first data row = 2); ``None`` for the whole file.
    column : str or None
        The column as named in the file (or as the contract names it if missing).
    message : str
        What is wrong and, where possible, how to fix it.
    severity : {"error", "warning"}
    """

    file: str
    row: int | None
    column: str | None
    message: str
    severity: Severity = "error"

    def __str__(self) -> str:
        where = self.file
        if self.row is not None:
            where += f", row {self.row}"
        if self.column is not None:
            where += f", column {self.column!r}"
        return f"{where}: {self.message}"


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


def format_problems(problems: list[Problem], total: int, limit: int = MAX_SHOWN) -> str:
    """One line per problem, at most ``limit`` lines, then ``... and N more (T in all)``."""
    lines = [str(p) for p in problems[:limit]]
    if total > len(lines):
        lines.append(f"... and {total - len(lines)} more ({total} in all)")
    return "\n".join(lines)


class InputError(TrackdegError, ValueError):
    """An input file (profile or operations) breaks the input contract of ``docs/INPUT.md``.

    Raised after the whole file has been read, with every error found: ``problems`` (the
    stored ones, located by file, row and column), ``count`` (all errors, also those not
    stored) and ``warnings`` (suspect but usable values, for information). Nothing computed
    from a file that raised this may be written anywhere.
    """

    def __init__(self, problems: list[Problem], count: int | None = None,
                 warnings: list[Problem] | None = None) -> None:
        self.problems = list(problems)
        self.count = len(self.problems) if count is None else count
        self.warnings = list(warnings or [])
        noun = "problem" if self.count == 1 else "problems"
        message = f"{self.count} input {noun}:\n" + format_problems(self.problems, self.count)
        super().__init__(message)

    @classmethod
    def from_logs(cls, *logs: ProblemLog) -> InputError:
        """One error carrying the errors and warnings of several files."""
        problems = [p for log in logs for p in log.errors]
        warnings = [p for log in logs for p in log.warnings]
        return cls(problems, sum(log.error_count for log in logs), warnings)


class SectionError(TrackdegError, ValueError):
    """A section cannot be built as asked: unknown mode or direction, a hotspot outside the
    track, negative N1/N3, or no way to choose N1/N3 (no explicit values and no calibration
    available in :mod:`trackdeg.core.model`)."""
