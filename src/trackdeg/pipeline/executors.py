"""Speed sweeps and parallel batches of solves.

Every figure of [1] has speed on its x-axis; :func:`sweep` solves one track at many speeds,
optionally over several processes. Work is split into contiguous chunks, one per process, so
each process warms its caches once; BLAS stays single-threaded in every worker.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from trackdeg.core.model import Result, SolverSettings, solve
from trackdeg.core.params import Track, Wheel
from trackdeg.errors import ParameterError

T = TypeVar("T")
R = TypeVar("R")


def parse_speeds(spec: str) -> np.ndarray:
    """``"10:300:5"`` -> 10, 15, ..., 300 km/h (inclusive); ``"80,140,300"`` -> those [km/h]."""
    try:
        if ":" in spec:
            start, stop, step = (float(x) for x in spec.split(":"))
            if step <= 0 or stop < start:
                raise ValueError
            n = int(np.floor((stop - start) / step + 1e-9)) + 1
            return start + step * np.arange(n)
        return np.array([float(x) for x in spec.split(",") if x.strip()])
    except ValueError:
        raise ParameterError("speeds", f"expected START:STOP:STEP or a comma list in km/h, got {spec!r}") from None


def _init_worker() -> None:
    """Worker-process set-up: one BLAS thread, the solver's allocator thresholds."""
    from trackdeg.pipeline.runtime import tune_allocator

    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    tune_allocator()
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        pass


def _run_chunk(func: Callable[[T], R], items: list[T]) -> list[R]:
    return [func(x) for x in items]


def parallel_map(
    func: Callable[[T], R],
    items: Sequence[T],
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
) -> list[R]:
    """``[func(x) for x in items]`` over ``jobs`` processes (fork), order kept.

    ``func`` must be picklable (a module-level function or a functools.partial of one).
    ``progress(n_done)`` is called after each finished chunk.
    """
    items = list(items)
    if jobs <= 1 or len(items) <= 1:
        out = []
        for x in items:
            out.append(func(x))
            if progress:
                progress(1)
        return out
    jobs = min(jobs, len(items))
    n_chunks = min(len(items), jobs * 4)
    bounds = np.linspace(0, len(items), n_chunks + 1).astype(int)
    chunks = [items[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    ctx = multiprocessing.get_context("fork")
    results: list[list[R]] = [[] for _ in chunks]
    with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_init_worker) as pool:
        futures = {pool.submit(_run_chunk, func, c): i for i, c in enumerate(chunks)}
        from concurrent.futures import as_completed

        for fut in as_completed(futures):
            i = futures[fut]
            results[i] = fut.result()
            if progress:
                progress(len(chunks[i]))
    return [r for chunk in results for r in chunk]


@dataclass(frozen=True)
class _SolveAt:
    track: Track
    wheel: Wheel
    settings: SolverSettings

    def __call__(self, speed: float) -> Result:
        return solve(self.track, self.wheel, speed, self.settings)


def sweep(
    track: Track,
    wheel: Wheel,
    speeds: Iterable[float],
    settings: SolverSettings | None = None,
    *,
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
) -> list[Result]:
    """:func:`trackdeg.core.model.solve` at every speed [m/s] of ``speeds``, in order."""
    settings = settings or SolverSettings()
    return parallel_map(_SolveAt(track, wheel, settings), list(speeds), jobs, progress)
