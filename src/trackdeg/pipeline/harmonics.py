"""The pipeline's sleeper harmonics: one calibration per group of alike sections, in the map step.

:func:`calibrate_harmonics` runs inside :func:`trackdeg.pipeline.steps.load_and_map` (the map
step, on the same ``mapper`` as the N1/N3 calibration: serial, the local process pool or a
Dask cluster), so every execution path (serial, ``--jobs``, Dask, the Prefect flow) gets the
same :class:`~trackdeg.network.harmonic_groups.GroupHarmonics` per group and hands them to the
solves in the jobs (:data:`trackdeg.pipeline.results.Job`). The pure logic (groups, the most
severe section, the check and refinement) is :mod:`trackdeg.network.harmonic_groups`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from trackdeg.core import SolverSettings
from trackdeg.errors import ConvergenceWarning
from trackdeg.network.harmonic_groups import GroupHarmonics, HarmonicsGroupKey, calibrate_group, worst_jobs
from trackdeg.network.sections import Section
from trackdeg.network.types import TrackOperations, TrafficClass
from trackdeg.pipeline import executors

__all__ = ["PIPELINE_SOLVER_SETTINGS", "calibrate_harmonics", "calibrate_job", "pair_jobs"]

#: The pipeline's solver settings: the solver's defaults (tolerance 0.5 % on quadrature +
#: harmonic truncation + period, histories on for the recordings) with automatic harmonics, as
#: ``trackdeg solve``; the map step fixes nh per group of alike sections
#: (:func:`calibrate_harmonics`, :mod:`trackdeg.network.harmonic_groups`) and each solve
#: checks it (:func:`evaluate_section`).
PIPELINE_SOLVER_SETTINGS = SolverSettings()


def pair_jobs(sections: Iterable[Section],
              operations: dict[tuple[str, str], TrackOperations]) -> list[tuple[Section, TrafficClass]]:
    """Every (section, traffic class) pair: each section under every class that runs on its
    track, in section order then the operations file's class order."""
    pairs: list[tuple[Section, TrafficClass]] = []
    for section in sections:
        ops = operations.get((section.hotspot.line_id, section.hotspot.track))
        pairs.extend((section, traffic) for traffic in (ops.traffic if ops is not None else ()))
    return pairs


def calibrate_job(job: tuple[Section, TrafficClass],
                  settings: SolverSettings = PIPELINE_SOLVER_SETTINGS) -> GroupHarmonics:
    """:func:`trackdeg.network.harmonic_groups.calibrate_group` of one group's most severe job,
    on one BLAS thread (the same digits on every path) and with its ConvergenceWarning kept
    from the warnings filter (a worker process may turn warnings into errors; the calibration's
    own convergence is re-checked on every section of the group)."""
    with executors.single_blas_thread(), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return calibrate_group(job[0], job[1], settings)


def calibrate_harmonics(pairs: Sequence[tuple[Section, TrafficClass]],
                        mapper: Callable[..., Iterable[Any]] | None = None) -> dict[HarmonicsGroupKey, GroupHarmonics]:
    """The sleeper harmonics of every group of ``pairs`` (:func:`~trackdeg.network.harmonic_groups.
    harmonics_group_key`: rail, reference support, sleeper spacing, wheel, speed), each
    calibrated on the group's most severe section (:func:`~trackdeg.network.harmonic_groups.
    worst_jobs`) with automatic harmonics by ``mapper(calibrate_job, jobs)`` (a process pool's or
    a Dask client's map, as the N1/N3 calibration; default the builtin ``map``)."""
    worst = worst_jobs(pairs)
    results = list((mapper or map)(calibrate_job, list(worst.values())))
    return dict(zip(worst, results, strict=True))
