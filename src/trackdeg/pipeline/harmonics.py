"""The pipeline's sleeper harmonics: one calibration per group of alike sections, in the map step.

:func:`calibrate_harmonics` runs inside :func:`trackdeg.pipeline.steps.load_and_map` (the map
step, on the same ``mapper`` as the N1/N3 calibration: serial, the local process pool or a
Dask cluster), so every execution path (serial, ``--jobs``, Dask, the Prefect flow) gets the
same :class:`~trackdeg.network.harmonic_groups.GroupHarmonics` per group and hands them to the
solves in the jobs (:data:`trackdeg.pipeline.results.Job`). The pure logic (groups, the most
severe section, the check and refinement) is :mod:`trackdeg.network.harmonic_groups`.
"""

from __future__ import annotations

import hashlib
import warnings
from collections import OrderedDict
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from trackdeg.core import SolverSettings
from trackdeg.errors import ConvergenceWarning
from trackdeg.network.harmonic_groups import GroupHarmonics, HarmonicsGroupKey, calibrate_group, worst_jobs
from trackdeg.network.sections import Section
from trackdeg.network.types import TrackOperations, TrafficClass
from trackdeg.pipeline import executors

__all__ = ["CALIBRATION_CACHE_SIZE", "PIPELINE_SOLVER_SETTINGS", "calibrate_harmonics", "calibrate_job",
           "calibration_key", "clear_calibrations", "iter_pair_jobs", "pair_jobs"]

#: The pipeline's solver settings: the solver's defaults (tolerance 0.5 % on quadrature +
#: harmonic truncation + period, histories on for the recordings) with automatic harmonics, as
#: ``trackdeg solve``; the map step fixes nh per group of alike sections
#: (:func:`calibrate_harmonics`, :mod:`trackdeg.network.harmonic_groups`) and each solve
#: checks it (:func:`evaluate_section`).
PIPELINE_SOLVER_SETTINGS = SolverSettings()


def iter_pair_jobs(sections: Iterable[Section],
                   operations: dict[tuple[str, str], TrackOperations]) -> Iterator[tuple[Section, TrafficClass]]:
    """Every (section, traffic class) pair: each section under every class that runs on its
    track, in section order then the operations file's class order, one at a time (a spilled
    run's sections are unpickled as the pairs stream past)."""
    for section in sections:
        ops = operations.get((section.hotspot.line_id, section.hotspot.track))
        for traffic in ops.traffic if ops is not None else ():
            yield section, traffic


def pair_jobs(sections: Iterable[Section],
              operations: dict[tuple[str, str], TrackOperations]) -> list[tuple[Section, TrafficClass]]:
    """:func:`iter_pair_jobs` as a list."""
    return list(iter_pair_jobs(sections, operations))


def calibrate_job(job: tuple[Section, TrafficClass],
                  settings: SolverSettings = PIPELINE_SOLVER_SETTINGS) -> GroupHarmonics:
    """:func:`trackdeg.network.harmonic_groups.calibrate_group` of one group's most severe job,
    on one BLAS thread (the same digits on every path) and with its ConvergenceWarning kept
    from the warnings filter (a worker process may turn warnings into errors; the calibration's
    own convergence is re-checked on every section of the group)."""
    with executors.single_blas_thread(), warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return calibrate_group(job[0], job[1], settings)


#: Calibrations kept by this process (:func:`calibrate_harmonics`), at most this many [-]: a
#: ``trackdeg serve`` process re-ranking an unchanged network night after night, or a session
#: running several networks, calibrates each group's most severe section once.
CALIBRATION_CACHE_SIZE = 4096
_calibrations: OrderedDict[str, GroupHarmonics] = OrderedDict()


def calibration_key(job: tuple[Section, TrafficClass], settings: SolverSettings = PIPELINE_SOLVER_SETTINGS) -> str:
    """SHA-256 of everything a calibration depends on (:func:`~trackdeg.network.harmonic_groups.
    calibrate_group`): the section's model track, mode and N1/N3, the class's wheel and speed,
    the settings and the solver version (:func:`trackdeg.pipeline.steps.canonical`: exact). Not
    the names, sleeper numbers or chainages: a re-surveyed or renamed stretch with the same
    physics is the same calibration."""
    from trackdeg.core import SOLVER_VERSION
    from trackdeg.pipeline.steps import canonical

    section, traffic = job
    physics = (section.track, section.mode, section.n1, section.n3, traffic.wheel, traffic.speed)
    text = f"{canonical(physics)}\n{canonical(settings)}\n{SOLVER_VERSION}"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def clear_calibrations() -> None:
    """Forget this process's calibrations (:data:`CALIBRATION_CACHE_SIZE`)."""
    _calibrations.clear()


def calibrate_harmonics(pairs: Iterable[tuple[Section, TrafficClass]],
                        mapper: Callable[..., Iterable[Any]] | None = None) -> dict[HarmonicsGroupKey, GroupHarmonics]:
    """The sleeper harmonics of every group of ``pairs`` (:func:`~trackdeg.network.harmonic_groups.
    harmonics_group_key`: rail, reference support, sleeper spacing, wheel, speed), each
    calibrated on the group's most severe section (:func:`~trackdeg.network.harmonic_groups.
    worst_jobs`) with automatic harmonics by ``mapper(calibrate_job, jobs)`` (a process pool's or
    a Dask client's map, as the N1/N3 calibration; default the builtin ``map``).

    A calibration this process already made for the very same job (:func:`calibration_key`:
    section, class, settings, solver version) is reused: the calibration is deterministic (one
    BLAS thread on every path), so the reused result is the one a fresh calibration gives."""
    worst = worst_jobs(pairs)
    keys = {group: calibration_key(job) for group, job in worst.items()}
    todo = [group for group in worst if keys[group] not in _calibrations]
    for group, result in zip(todo, (mapper or map)(calibrate_job, [worst[g] for g in todo]), strict=True):
        _calibrations[keys[group]] = result
    out = {}
    for group in worst:
        _calibrations.move_to_end(keys[group])
        out[group] = _calibrations[keys[group]]
    while len(_calibrations) > CALIBRATION_CACHE_SIZE:
        _calibrations.popitem(last=False)
    return out
