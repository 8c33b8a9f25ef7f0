"""Speed sweeps: one track solved at many speeds, optionally over several processes.

Every figure of [1] has speed on its x-axis; :func:`sweep` solves one track at every speed of
a list, :func:`sweep_case` a case file's period (N1/N3 re-chosen per speed where the file
leaves them open); :func:`parse_speeds` reads the CLI's ``START:STOP:STEP`` or comma lists.
Along a sweep the automatic harmonic count is carried from one speed to the next (the
required nh changes slowly with speed): each solve starts its search one below the previous
speed's nh, and is checked exactly as a single solve is. The processes are
:func:`trackdeg.pipeline.executors.parallel_map`'s (re-exported here): contiguous chunks, one
per process, each carrying its own harmonic count; BLAS stays single-threaded in every worker.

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
from trackdeg.core.solver import next_start_harmonics
from trackdeg.errors import ParameterError
from trackdeg.io.case import Case
from trackdeg.io.case import sweep_case as _serial_case_sweep
from trackdeg.pipeline.executors import parallel_map

__all__ = ["SolveAt", "SweepChunk", "parallel_map", "parse_speeds", "sweep", "sweep_case"]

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
    speed [m/s]."""

    track: Track
    wheel: Wheel
    settings: SolverSettings

    def __call__(self, speed: float) -> Result:
        """The solve at ``speed`` [m/s]."""
        return solve(self.track, self.wheel, speed, self.settings)


@dataclass(frozen=True)
class SweepChunk:
    """A picklable function of a contiguous chunk of speeds [m/s]: ``track`` solved at each in
    order, the automatic harmonic count carried from one speed to the next."""

    track: Track
    wheel: Wheel
    settings: SolverSettings

    def __call__(self, speeds: list[float]) -> list[Result]:
        """The solves at ``speeds`` [m/s], in order."""
        out: list[Result] = []
        start: int | None = None
        for v in speeds:
            r = solve(self.track, self.wheel, v, self.settings, start_harmonics=start)
            out.append(r)
            if self.settings.harmonics is None:
                start = next_start_harmonics(r.settings["sleeper_harmonics"])
        return out


@dataclass(frozen=True)
class _CaseChunk:
    case: Case

    def __call__(self, speeds: list[float]) -> list[Result]:
        return _serial_case_sweep(self.case, speeds)


def _chunks(items: list[float], jobs: int) -> list[list[float]]:
    n = max(1, min(jobs, len(items)))
    bounds = [round(i * len(items) / n) for i in range(n + 1)]
    return [items[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


def _run(fn: Callable[[list[float]], list[Result]], speeds: list[float], jobs: int,
         progress: Callable[[int], None] | None) -> list[Result]:
    chunks = _chunks(speeds, jobs)
    if jobs <= 1 or len(chunks) == 1:
        out = fn(speeds)
        if progress is not None:
            progress(len(out))
        return out
    out = [r for part in parallel_map(fn, chunks, jobs) for r in part]
    if progress is not None:
        progress(len(out))
    return out


def sweep(track: Track, wheel: Wheel, speeds: Iterable[float], settings: SolverSettings | None = None, *,
          jobs: int = 1, progress: Callable[[int], None] | None = None) -> list[Result]:
    """:func:`trackdeg.core.solver.solve` at every speed [m/s] of ``speeds``, in order, over
    ``jobs`` processes (contiguous chunks, the automatic harmonic count carried within each);
    ``progress(n)`` once, with the number of speeds solved, when all are done."""
    settings = settings or SolverSettings()
    return _run(SweepChunk(track, wheel, settings), [float(v) for v in speeds], jobs, progress)


def sweep_case(case: Case, speeds: Iterable[float], *, jobs: int = 1,
               progress: Callable[[int], None] | None = None) -> list[Result]:
    """A case file's period at every speed [m/s] of ``speeds`` (N1/N3 re-chosen per speed where
    the file leaves them open, no displacement histories, :func:`trackdeg.io.case.sweep_case`),
    over ``jobs`` processes as :func:`sweep`."""
    return _run(_CaseChunk(case), [float(v) for v in speeds], jobs, progress)
