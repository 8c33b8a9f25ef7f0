"""The exceptions trackdeg raises, one place for all of them.

Every exception trackdeg raises on purpose is defined here and derives from
:class:`TrackdegError`; :class:`ConvergenceWarning` is the one warning. Every message names what
is wrong and, where there are valid alternatives, lists them. This module imports only the
standard library, so every layer of the package may import it.

Row numbering of :class:`Problem`: ``row`` is the line number in the CSV file, header = line 1,
so the first data row is row 2 (what a text editor or spreadsheet shows). For Parquet the same
numbering is used (header counted as row 1, first record = row 2) so a CSV and a Parquet export
of the same table give the same numbers. ``row`` is ``None`` for problems of the whole file or
column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, Protocol

Severity = Literal["error", "warning"]

#: The most problems named in an :class:`InputError` message; the rest are counted.
MAX_SHOWN = 50


class TrackdegError(Exception):
    """Base class of every error trackdeg raises on purpose."""


# --------------------------------------------------------------------------------------
# Model and case files
# --------------------------------------------------------------------------------------
class ParameterError(TrackdegError, ValueError):
    """A model parameter is non-physical: non-positive mass or stiffness, negative damping,
    r < 0, NaN, speed <= 0 or at/above the track's critical speed.

    ``parameter`` names the offending parameter (as the user wrote it where known).
    """

    def __init__(self, parameter: str, problem: str) -> None:
        self.parameter = parameter
        self.problem = problem
        super().__init__(f"{parameter}: {problem}")


class CaseFileError(TrackdegError):
    """A case file (JSON) does not match ``schemas/v1/case.schema.json`` or holds a
    non-physical value. ``key`` is the JSON path of the offending key."""

    def __init__(self, path: str, key: str, problem: str) -> None:
        self.path = path
        self.key = key
        self.problem = problem
        super().__init__(f"{path}: {key}: {problem}")


class ConvergenceWarning(UserWarning):
    """A result did not reach its requested tolerance; the result carries
    ``converged=False`` and the achieved error estimate."""


# --------------------------------------------------------------------------------------
# Input files (profile and operations) and sections
# --------------------------------------------------------------------------------------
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


def format_problems(problems: list[Problem], total: int, limit: int = MAX_SHOWN) -> str:
    """One line per problem, at most ``limit`` lines, then ``... and N more (T in all)``."""
    lines = [str(p) for p in problems[:limit]]
    if total > len(lines):
        lines.append(f"... and {total - len(lines)} more ({total} in all)")
    return "\n".join(lines)


class ProblemSource(Protocol):
    """What :meth:`InputError.from_logs` reads of a problem collector
    (:class:`trackdeg.io.problems.ProblemLog`)."""

    @property
    def errors(self) -> Sequence[Problem]: ...
    @property
    def warnings(self) -> Sequence[Problem]: ...
    @property
    def error_count(self) -> int: ...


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
    def from_logs(cls, *logs: ProblemSource) -> InputError:
        """One error carrying the errors and warnings of several files (each a
        :class:`trackdeg.io.problems.ProblemLog`)."""
        problems = [p for log in logs for p in log.errors]
        warnings = [p for log in logs for p in log.warnings]
        return cls(problems, sum(log.error_count for log in logs), warnings)


class SectionError(TrackdegError, ValueError):
    """A section cannot be built as asked: unknown mode or direction, a hotspot outside the
    track, negative N1/N3, no way to choose N1/N3 (no explicit values and no calibration
    available in :mod:`trackdeg.network.lengths`), or a detection parameter out of range
    (:mod:`trackdeg.network.detection`: half window < 1, threshold outside (0, 1], negative
    merge gap)."""


# --------------------------------------------------------------------------------------
# The hotspot store
# --------------------------------------------------------------------------------------
# No store message carries a password: every URL in a message goes through
# :func:`trackdeg.io.settings.mask_url`.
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


# --------------------------------------------------------------------------------------
# Recordings
# --------------------------------------------------------------------------------------
class RecordingError(TrackdegError, ValueError):
    """A record handed to a recording writer is inconsistent (array lengths, naive datetime), or a
    recording file cannot be read (missing, not an MCAP/RRD file)."""


# --------------------------------------------------------------------------------------
# Solver internals
# --------------------------------------------------------------------------------------
class SolverInvariantError(TrackdegError, RuntimeError):
    """An internal consistency check of the frequency-domain solver failed (for example a
    quadrature node missing from the kernel's cache of prepared frequency data). Not caused by
    the input: a defect in trackdeg, to be reported."""


# --------------------------------------------------------------------------------------
# Studies
# --------------------------------------------------------------------------------------
class StudyDataError(TrackdegError, KeyError):
    """A study's table has no row at the requested speed with the requested labels (a key
    number asked of a grid that does not hold it). ``column`` names the value asked for."""

    def __init__(self, column: str, problem: str) -> None:
        self.column = column
        self.problem = problem
        super().__init__(f"{column}: {problem}")

    def __str__(self) -> str:
        return f"{self.column}: {self.problem}"


class StoreQueryError(StoreError, ValueError):
    """A read of the store was asked for with an invalid argument (for example ``top < 1`` in
    :func:`trackdeg.store.hotspots` or :func:`trackdeg.store.network_hotspots`)."""


# --------------------------------------------------------------------------------------
# Deployment (the nightly service)
# --------------------------------------------------------------------------------------
class DeploymentError(TrackdegError):
    """The nightly deployment cannot be registered or served: no Prefect API
    (``PREFECT_API_URL`` unset for ``trackdeg deploy`` / ``serve``), a server that does not answer, a work
    pool of that name that is not a process pool, or an invalid ``--cron`` / ``--db`` value."""


class StoreFileError(StoreConnectionError):
    """The SQLite file named as the store is not a trackdeg store: not a SQLite database at all
    (any other file, a damaged database), a directory, or a SQLite database of some other
    program (tables, but no trackdeg schema). ``path`` is the file."""

    def __init__(self, path: str, problem: str) -> None:
        self.path = path
        self.problem = problem
        super().__init__(f"{path}: not a trackdeg store: {problem}")


# --------------------------------------------------------------------------------------
# The network run's targets and the flow's parameters
# --------------------------------------------------------------------------------------
class OutputDirError(TrackdegError, ValueError):
    """The output folder of a run (``--out``, ``TRACKDEG_OUT_DIR``, the flow's ``out_dir``)
    cannot take the recordings: it is a file, it cannot be created (a parent is a file or not
    writable) or it is not writable. Raised before any solve."""


class FlowParameterError(TrackdegError, ValueError):
    """A parameter of the ``rank-network`` flow is refused: a ``db_url`` that carries a password
    (flow parameters are stored in the Prefect database and shown in its UI; pass the name of a
    Prefect ``Secret`` block in ``db_url_secret``, or set ``TRACKDEG_DB_URL`` where the flow runs),
    both ``db_url`` and ``db_url_secret``, or a ``Secret`` block that cannot be loaded or holds
    no URL."""


class MissingCoordinatesError(TrackdegError, ValueError):
    """A map output (``trackdeg worklist --format geojson``) asked of hotspots without
    coordinates: neither the profile's ``longitude_deg`` / ``latitude_deg`` nor a geometry file
    (``--geometry``) places them. The message says what is needed."""


class SettingsError(TrackdegError, ValueError):
    """A ``TRACKDEG_*`` environment variable holds a value its setting cannot take (not a
    number, a negative or non-finite threshold); the message names the variable, its value and
    what is expected. The command line exits 2 with it."""
