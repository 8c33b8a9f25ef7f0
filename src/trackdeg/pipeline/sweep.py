"""Speed sweeps: one track solved at many speeds, optionally over several processes.

Every figure of [1] has speed on its x-axis; :func:`sweep` solves one track at every speed of
a list (:func:`parse_speeds` reads the CLI's ``START:STOP:STEP`` or comma lists). The processes
are :func:`trackdeg.pipeline.executors.parallel_map`'s (re-exported here): contiguous chunks,
one per process, so each process warms its caches once; BLAS stays single-threaded in every
worker.

Importing this module imports numpy, scipy and the solver only (the solver-only install's
``trackdeg sweep``).

[1] Sadri, Lu & Steenbergen (2019), the track model of :mod:`trackdeg.core`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from trackdeg.core import Result, SolverSettings, solve
from trackdeg.core.params import Track, Wheel
from trackdeg.errors import ParameterError
from trackdeg.pipeline.executors import parallel_map

__all__ = ["SolveAt", "parallel_map", "parse_speeds", "sweep"]

#: Slack of the ``START:STOP:STEP`` count, so that STOP itself is kept despite rounding [-].
_STEP_SLACK = 1e-9


def parse_speeds(spec: str) -> np.ndarray:
    """Speeds of a CLI speed list [km/h].

    ``"10:300:5"`` -> 10, 15, ..., 300 (START:STOP:STEP, STOP included); ``"80,140,300"`` ->
    those. Raises :class:`~trackdeg.errors.ParameterError` (parameter ``speeds``) for anything
    else, a STEP <= 0 or a STOP below START.
    """
    problem = ParameterError("speeds", f"expected START:STOP:STEP or a comma list in km/h, got {spec!r}")
    parts = spec.split(":") if ":" in spec else [x for x in spec.split(",") if x.strip()]
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise problem from None
    if ":" not in spec:
        return np.array(values)
    if len(values) != 3:
        raise problem
    start, stop, step = values
    if step <= 0 or stop < start:
        raise problem
    n = int(np.floor((stop - start) / step + _STEP_SLACK)) + 1
    return start + step * np.arange(n)


@dataclass(frozen=True)
class SolveAt:
    """``solve(track, wheel, speed, settings)`` as a picklable one-argument function of the
    speed [m/s] (what :func:`parallel_map` maps over)."""

    track: Track
    wheel: Wheel
    settings: SolverSettings

    def __call__(self, speed: float) -> Result:
        """The solve at ``speed`` [m/s]."""
        return solve(self.track, self.wheel, speed, self.settings)


def sweep(track: Track, wheel: Wheel, speeds: Iterable[float], settings: SolverSettings | None = None, *,
          jobs: int = 1, progress: Callable[[int], None] | None = None) -> list[Result]:
    """:func:`trackdeg.core.solver.solve` at every speed [m/s] of ``speeds``, in order, over
    ``jobs`` processes; ``progress(n_done)`` as in :func:`parallel_map`."""
    settings = settings or SolverSettings()
    return parallel_map(SolveAt(track, wheel, settings), list(speeds), jobs, progress)
