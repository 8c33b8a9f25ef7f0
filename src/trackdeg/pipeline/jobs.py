"""The jobs of a network run: every (section, traffic class, group harmonics), one at a time or
in pieces.

A run's jobs are built from its (possibly spilled, :mod:`trackdeg.pipeline.spill`) sections as
they are needed: :func:`job_pieces` hands the solve step one piece of :data:`PIECE_JOBS` jobs at
a time, so the memory of the jobs and of their evaluations is one piece, whatever the network's
size.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator

from trackdeg._iterables import batched
from trackdeg.network.harmonic_groups import harmonics_group_key
from trackdeg.pipeline.harmonics import iter_pair_jobs
from trackdeg.pipeline.results import Job, MappedNetwork

__all__ = ["PIECE_JOBS", "count_jobs", "evaluation_jobs", "iter_evaluation_jobs", "job_pieces"]


def iter_evaluation_jobs(mapped: MappedNetwork) -> Iterator[Job]:
    """Every (section, traffic class, group harmonics) job of the network, one at a time: each
    section under every class that runs on its track (:func:`iter_pair_jobs`), with its group's
    harmonics from the map step (:attr:`MappedNetwork.harmonics`; None, i.e. automatic, for a
    group it lacks)."""
    for s, t in iter_pair_jobs(mapped.sections, mapped.network.operations):
        yield s, t, mapped.harmonics.get(harmonics_group_key(s, t))


def evaluation_jobs(mapped: MappedNetwork) -> list[Job]:
    """:func:`iter_evaluation_jobs` as a list."""
    return list(iter_evaluation_jobs(mapped))


def count_jobs(mapped: MappedNetwork) -> int:
    """How many jobs :func:`iter_evaluation_jobs` yields (without building them) [-]."""
    ops = mapped.network.operations
    n = 0
    for s in mapped.sections:
        o = ops.get((s.hotspot.line_id, s.hotspot.track))
        n += len(o.traffic) if o is not None else 0
    return n


#: Jobs solved per piece of a run (:func:`job_pieces`): a run's solves go to the workers one
#: piece at a time and each piece's evaluations are spilled before the next is built, so the
#: memory of the solve step is one piece, whatever the network's size [-].
PIECE_JOBS = 2000


def job_pieces(jobs: Iterable[Job], size: int | None = None) -> Iterator[list[Job]]:
    """``jobs`` in consecutive lists of at most ``size`` (default :data:`PIECE_JOBS`, read at
    the call), in order."""
    return batched(jobs, PIECE_JOBS if size is None else size)
