"""The exceptions trackdeg raises, one place for all of them.

Every message names what is wrong and, where there are valid alternatives, lists them.
"""

from __future__ import annotations


class TrackdegError(Exception):
    """Base class of every error trackdeg raises on purpose."""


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
