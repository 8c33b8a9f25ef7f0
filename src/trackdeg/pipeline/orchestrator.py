"""The one orchestrator of a network run: :func:`evaluate_network`.

It sequences the steps of :mod:`trackdeg.pipeline.steps` — check the targets, map, solve,
store, record — and
builds the timings and the :class:`~trackdeg.pipeline.results.NetworkResult`; nothing else in
the package does. *How* each step runs is a :class:`Runner`: small frozen bundle of callables,
one per step. :func:`local_runner` (the default) calls the step functions directly, with the
solves and N1/N3 calibrations over local processes or a Dask cluster
(:mod:`trackdeg.pipeline.executors`); the Prefect flow (:mod:`trackdeg.orchestration.flow`)
passes a runner whose callables are Prefect tasks around the same step functions (caching,
retries, batching, the artifact), so the sequence, the staging of the recordings and the
result are written once, here.

The run's ranking is computed once (:func:`trackdeg.pipeline.steps.rank_run`) and handed to
the store, the result's top hotspots and line summary, and the recordings.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, date, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from trackdeg.network.detection import DetectionSettings
from trackdeg.network.evaluation import Evaluation
from trackdeg.network.ranking import HotspotScore
from trackdeg.pipeline import executors, preflight, steps
from trackdeg.pipeline import jobs as run_jobs
from trackdeg.pipeline.campaign import campaign_date
from trackdeg.pipeline.results import Job, MappedNetwork, NetworkResult, RecordingPaths, StoreInputs
from trackdeg.pipeline.spill import Spill, SpillFolder

if TYPE_CHECKING:
    from trackdeg.store import RunOutcome


class MapStep(Protocol):
    """``map(profile, operations, mapping)``: step 1, :func:`trackdeg.pipeline.steps.load_and_map`
    of the two files with the mapping parameters ``mapping`` (``mode``, ``n1``, ...)."""

    def __call__(self, profile: str | Path, operations: str | Path, mapping: Mapping[str, Any]) -> MappedNetwork: ...


class RecordStep(Protocol):
    """``record(mapped, evaluations, inputs, ranking, outcome, out_dir, db_url)``: step 4,
    :func:`trackdeg.pipeline.steps.record_run`."""

    def __call__(self, mapped: MappedNetwork, evaluations: Sequence[Evaluation], inputs: StoreInputs,
                 ranking: Sequence[HotspotScore], outcome: RunOutcome, out_dir: str | Path,
                 db_url: str | None) -> RecordingPaths: ...


#: ``solve(jobs)``: step 2, :func:`trackdeg.pipeline.steps.evaluate_section` of every job, in order.
SolveStep = Callable[[list[Job]], list[Evaluation]]
#: ``store(db_url, inputs, ranking)``: step 3, :func:`trackdeg.pipeline.steps.write_store`.
StoreStep = Callable[[str | None, StoreInputs, Sequence[HotspotScore]], "RunOutcome"]
#: ``report(result)``: publish the finished result (the flow's artifact).
ReportStep = Callable[[NetworkResult], Any]


@dataclass(frozen=True)
class Runner:
    """How :func:`evaluate_network` runs each step (the order is its own, not the runner's).

    Attributes
    ----------
    map : MapStep
    solve : SolveStep
    store : StoreStep
    record : RecordStep
    report : ReportStep, optional
        Called last with the result (default: nothing).
    release : callable
        Called right after the solves: frees the worker processes, whose memory the store
        and the recordings do not need (default
        :func:`trackdeg.pipeline.executors.release_local_pool`).
    """

    map: MapStep
    solve: SolveStep
    store: StoreStep
    record: RecordStep
    report: ReportStep | None = None
    release: Callable[[], None] = field(default=executors.release_local_pool)


def _load_and_map(profile: str | Path, operations: str | Path, mapping: Mapping[str, Any], *,
                  mapper: Callable[..., Any]) -> MappedNetwork:
    return steps.load_and_map(profile, operations, mapper=mapper, **mapping)


def local_runner(*, jobs: int = 1, dask_address: str | Any | None = None,
                 progress: Callable[[int], None] | None = None) -> Runner:
    """The steps called directly in this process: the N1/N3 calibrations over the shared pool
    of ``jobs`` processes and the solves over ``jobs`` forked processes
    (:func:`trackdeg.pipeline.steps.solve_all`), or both on the Dask cluster at
    ``dask_address`` (an address or a ``distributed.Client``). ``progress(n_done_now)`` after
    each solve (or batch of solves)."""
    mapper = executors.dask_mapper(dask_address) if dask_address is not None else executors.local_mapper(jobs)
    return Runner(
        map=functools.partial(_load_and_map, mapper=mapper),
        solve=functools.partial(steps.solve_all, n_jobs=jobs, dask_address=dask_address, progress=progress),
        store=steps.write_store,
        record=steps.record_run,
    )


def evaluate_network(profile: str | Path, operations: str | Path, db_url: str | None = None,
                     out_dir: str | Path = "out", *, jobs: int = 1, dask_address: str | Any | None = None,
                     recordings: bool = True, progress: Callable[[int], None] | None = None,
                     on_total: Callable[[int], None] | None = None, label: str | None = None,
                     runner: Runner | None = None, measured_on: date | None = None,
                     detection: DetectionSettings | None = None, spill_parent: str | Path | None = None,
                     **mapping: Any) -> NetworkResult:
    """One network run: check the store and the output folder, map, solve, store, record (and
    report), timed step by step.

    The store and (with ``recordings``) ``out_dir`` are checked first
    (:func:`trackdeg.pipeline.preflight.check_run_targets`): an unreachable or read-only store,
    an output folder that is a file or not writable fail before the files are read.

    Parameters
    ----------
    profile, operations : path
        The measurement files (``docs/INPUT.md``).
    db_url : str, optional
        Store URL; default :func:`trackdeg.io.settings.resolve_db_url`.
    out_dir : path
        Folder for ``run-<id>-<key8>.mcap`` / ``.rrd`` (created if needed; may be its own
        file system: the recordings are staged inside it).
    jobs : int
        Local solver processes (of the default runner).
    dask_address : str or distributed.Client, optional
        Run the N1/N3 and harmonic calibrations and the solves on this Dask cluster instead
        (of the default runner).
    recordings : bool
        Write the MCAP and Rerun files.
    progress : callable, optional
        ``progress(n_done_now)`` after each solve (of the default runner).
    on_total : callable, optional
        ``on_total(n)`` once the number of solves is known.
    label : str, optional
        Free text stored with the run.
    runner : Runner, optional
        How the steps run; default :func:`local_runner` of ``jobs``, ``dask_address`` and
        ``progress`` (which a given runner ignores).
    measured_on : date, optional
        The campaign's measurement date (else the profile's ``measured_on`` column; both given
        and different: :class:`~trackdeg.errors.InputError` before any solve).
    detection : DetectionSettings, optional
        The detection settings (threshold, half window, merge gap, mode); they may not also be
        given in ``mapping``.
    spill_parent : path, optional
        Where the run's :class:`~trackdeg.pipeline.spill.SpillFolder` goes (default the system's
        temporary folder, ``TMPDIR``): the sections, profiles, evaluations and store inputs of the
        run live there, not in memory, while it runs (about 20 kB per evaluation), and the folder
        is removed when the run ends, whatever happens.
    **mapping
        ``mode``, ``half_window``, ``threshold``, ``merge_gap``, ``n1``, ``n3`` of
        :func:`trackdeg.pipeline.steps.load_and_map` (anything else is a TypeError there).

    Returns
    -------
    NetworkResult
        Timings [s]: ``check_s`` (the targets' checks), ``map_s``, ``profiles_s``, ``solve_s``,
        ``store_s``, ``recordings_s``, ``total_s``.

    Raises
    ------
    trackdeg.errors.StoreError, trackdeg.errors.OutputDirError
        From the checks, before any work.
    trackdeg.errors.InputError
        For bad files, before any solve; nothing is written.
    """
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    preflight.check_run_targets(db_url, out_dir if recordings else None)
    check_s = time.perf_counter() - t0
    if runner is None:
        runner = local_runner(jobs=jobs, dask_address=dask_address, progress=progress)
    if detection is not None:
        both = sorted(set(mapping) & set(detection.as_mapping()))
        if both:
            raise TypeError(f"evaluate_network: {', '.join(both)} given both in detection and as keywords")
        mapping = {**detection.as_mapping(), **mapping}
    with SpillFolder(spill_parent) as spill:
        mapped = runner.map(profile, operations, {**mapping, "spill_dir": str(spill.path)})
        measured_on = campaign_date(mapped, measured_on)  # a contradiction fails before the solves
        if on_total:
            on_total(run_jobs.count_jobs(mapped))
        t1 = time.perf_counter()
        # the solves one piece at a time, each piece's evaluations spilled before the next is built
        evaluations: Spill[Evaluation] = spill.spill("evaluations")
        for piece in run_jobs.job_pieces(run_jobs.iter_evaluation_jobs(mapped)):
            evaluations.extend(runner.solve(piece))
        runner.release()
        t2 = time.perf_counter()
        timings = {"check_s": check_s, **mapped.timings, "solve_s": t2 - t1}
        inputs = steps.assemble_store_inputs(mapped, evaluations, started_at=started, timings=timings, label=label,
                                             measured_on=measured_on, spill_dir=spill.path)
        ranking = steps.rank_run(inputs)
        outcome = runner.store(db_url, inputs, ranking)
        t3 = time.perf_counter()
        timings["store_s"] = t3 - t2
        paths = runner.record(mapped, evaluations, inputs, ranking, outcome, out_dir, db_url) if recordings else None
        timings["recordings_s"] = time.perf_counter() - t3
        timings["total_s"] = time.perf_counter() - t0
        result = NetworkResult(outcome.run_id, outcome.run_key, outcome.created, len(mapped.sections),
                               len(evaluations), steps.top_hotspots(inputs, ranking), paths, timings,
                               steps.line_summary(inputs, ranking))
    if runner.report is not None:
        runner.report(result)
    return result
