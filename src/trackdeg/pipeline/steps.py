"""The network ranking pipeline as plain functions (no orchestrator inside).

One run takes a network's two measurement files to a ranked, stored, replayable result, in
fixed steps (the ``ModelChain`` pattern of pvlib):

1. :func:`load_and_map` — validate and ingest both files and map every track's hotspots to
   model sections (:func:`trackdeg.pipeline.mapping.map_network`), plus a decimated stiffness profile
   per track for the store and the recordings;
2. :func:`evaluation_jobs` + :func:`evaluate_section` — one solve per section x traffic class
   of the section's track. :func:`evaluate_section` is pure, with picklable inputs and
   output: it is the unit a Prefect task maps over, a Dask worker runs, or a process pool
   calls;
3. :func:`assemble_store_inputs` — the store's input dataclasses (ranking happens in the store);
4. :func:`build_recordings` — MCAP and Rerun files (:mod:`trackdeg.io.recordings`);
5. :func:`evaluate_network` — all of it, sequenced, with parallel solves over local processes
   or a Dask cluster; used by the CLI's ``--no-prefect``, the tests and the benchmarks. The
   Prefect flow (:mod:`trackdeg.orchestration.flow`) calls the same steps as tasks.

Sections are built for the track's fastest traffic class (N1/N3 calibrated for the longest
downstream wake, see :mod:`trackdeg.network.sections`); every other class of the track is evaluated on
the same section at its own speed and wheel. The period is therefore at least as long as the
slower classes need, which only costs solve time.

Failure rules: the store is written in one transaction (:func:`trackdeg.store.write_run`),
and recordings are written into a temporary folder next to ``out_dir`` and moved in only
after the store write succeeded, so a run that fails before or in the store write leaves both
as they were. The recordings need the store's run and hotspot ids, so they come after it: if
writing them fails, the (complete, correct) run stays stored and ``out_dir`` is untouched; a
re-run finds the run by its key (``created=False``) and writes the recordings.

Units: SI inside (m, m/s, N, J); the store's and recordings' field names carry their units
(km/h, kN, MN/m) and every conversion is commented where it happens.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import math
import pickle
import shutil
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from trackdeg.core.model import (
    SOLVER_VERSION,
    SolverSettings,
    network_lengths_key,
    network_section_lengths,
    prime_network_lengths,
    solve,
)
from trackdeg.core.params import Track
from trackdeg.errors import ConvergenceWarning
from trackdeg.io.readers import TrackOperations, TrackProfile, TrafficClass
from trackdeg.network.sections import (
    DEFAULT_HALF_WINDOW,
    DEFAULT_MERGE_GAP,
    DEFAULT_THRESHOLD,
    Section,
    TrackAnalysis,
)
from trackdeg.pipeline.mapping import NetworkMap, SectionBuilder, map_network

#: The pipeline's solver settings: one sleeper harmonic, validated within 0.5 % of nh = 8 on
#: the indicators at ~20 ms per solve (``validation/``); histories on, for the recordings.
PIPELINE_SOLVER_SETTINGS = SolverSettings(harmonics=1)

#: Longest per-track stiffness profile handed to the store and the recordings [points]:
#: longer ones keep each block's softest sleeper (as :func:`trackdeg.store.write.decimate_profile`).
MAX_PROFILE_POINTS = 5000

#: Hotspots shown in the console and the Prefect artifact.
TOP_N = 10

# 1 m/s = 3.6 km/h; 1 kN = 1e3 N; 1 MN/m = 1e6 N/m.
_KMH_PER_M_S = 3.6
_N_PER_KN = 1e3
_N_PER_M_PER_MN_PER_M = 1e6


# --------------------------------------------------------------------------------------
# Step 1: ingest and map
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrackProfileData:
    """The (decimated) measured profile of one track, for the store and the recordings.

    Attributes
    ----------
    line_id, track : str
    step : int
        Sleepers per kept point (1 = every sleeper); a block keeps its softest sleeper.
    sleeper : tuple of int
        Sleeper numbers as in the file.
    chainage_m : tuple of float
        [m].
    stiffness_MN_per_m : tuple of float
        Measured support stiffness [MN/m].
    baseline_MN_per_m : tuple of float
        Rolling-median baseline at the same sleepers [MN/m].
    r : tuple of float
        Stiffness ratio k / baseline [-].
    sleeper_spacing_m : float
        Design sleeper spacing of the track [m].
    """

    line_id: str
    track: str
    step: int
    sleeper: tuple[int, ...]
    chainage_m: tuple[float, ...]
    stiffness_MN_per_m: tuple[float, ...]
    baseline_MN_per_m: tuple[float, ...]
    r: tuple[float, ...]
    sleeper_spacing_m: float = 0.6


@dataclass(frozen=True)
class MappedNetwork:
    """What :func:`load_and_map` found: the network map, per-track profiles and provenance.

    Attributes
    ----------
    network : NetworkMap
    profiles : dict
        (line_id, track) -> :class:`TrackProfileData`.
    input_hashes : dict
        SHA-256 (hex) of the files' bytes, ``{"profile": ..., "operations": ...}``.
    parameters : dict
        The mapping parameters that change the result (part of the run key).
    timings : dict
        ``map_s`` (validation, ingest and sections) and ``profiles_s`` (the stored profiles,
        built during the mapping pass) [s].
    """

    network: NetworkMap
    profiles: dict[tuple[str, str], TrackProfileData]
    input_hashes: dict[str, str]
    parameters: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def sections(self) -> list[Section]:
        """The model sections (one per hotspot and direction of travel)."""
        return self.network.sections


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of the bytes of ``path``, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _decimate_indices(stiffness: np.ndarray, max_points: int) -> tuple[int, np.ndarray]:
    """``(step, indices)``: every index, or each block's softest when longer than ``max_points``."""
    n = stiffness.size
    step = max(1, -(-n // max_points))  # ceil(n / max_points)
    if step == 1:
        return 1, np.arange(n)
    starts = np.arange(0, n, step)
    idx = [a + int(np.argmin(stiffness[a:a + step])) for a in starts]
    return step, np.asarray(idx, dtype=int)


def track_profile_data(prof: TrackProfile, analysis: TrackAnalysis, ops: TrackOperations | None,
                       max_points: int = MAX_PROFILE_POINTS) -> TrackProfileData:
    """The decimated stiffness, baseline and r profile of one track (a
    :class:`~trackdeg.io.readers.TrackProfile` and its :func:`~trackdeg.network.sections.analyse_track`)."""
    k = prof.ballast_stiffness
    step, idx = _decimate_indices(k, max_points)
    return TrackProfileData(
        line_id=prof.line_id, track=prof.track, step=step,
        sleeper=tuple(int(s) for s in prof.sleeper[idx]),
        chainage_m=tuple(float(x) for x in prof.chainage[idx]),
        # N/m -> MN/m
        stiffness_MN_per_m=tuple(float(x) / _N_PER_M_PER_MN_PER_M for x in k[idx]),
        baseline_MN_per_m=tuple(float(x) / _N_PER_M_PER_MN_PER_M for x in analysis.baseline[idx]),
        r=tuple(float(x) for x in analysis.r[idx]),
        sleeper_spacing_m=ops.sleeper_spacing if ops is not None else 0.6,
    )


def track_profiles(profile_path: str | Path, operations: dict[tuple[str, str], TrackOperations], *,
                   half_window: int = DEFAULT_HALF_WINDOW, threshold: float = DEFAULT_THRESHOLD,
                   merge_gap: int = DEFAULT_MERGE_GAP,
                   max_points: int = MAX_PROFILE_POINTS) -> dict[tuple[str, str], TrackProfileData]:
    """:func:`track_profile_data` of every track of a validated profile file, in a streaming
    pass of its own (:func:`load_and_map` collects them during its mapping pass instead)."""
    from trackdeg.io.readers import iter_profile
    from trackdeg.network.sections import analyse_track

    out: dict[tuple[str, str], TrackProfileData] = {}
    for prof in iter_profile(profile_path, operations):
        analysis = analyse_track(prof, half_window=half_window, threshold=threshold, merge_gap=merge_gap)
        out[prof.key] = track_profile_data(prof, analysis, operations.get(prof.key), max_points)
    return out


def load_and_map(profile_path: str | Path, operations_path: str | Path, *, mode: str = "idealised",
                 half_window: int = DEFAULT_HALF_WINDOW, threshold: float = DEFAULT_THRESHOLD,
                 merge_gap: int = DEFAULT_MERGE_GAP, n1: int | None = None,
                 n3: int | None = None, mapper: Callable[..., Iterable[Any]] | None = None) -> MappedNetwork:
    """Step 1: validate, ingest and map both files to sections, in one pass over the files.

    With N1/N3 left to the calibration and a ``mapper``, the pass builds throw-away sections
    only to collect every hotspot's calibration key, and keeps each track's analysis; the keys
    are calibrated with ``mapper(func, keys)`` (a process pool's or a Dask client's map: they are
    independent), then the sections are built from the kept analyses with the calibrated
    lengths (:class:`~trackdeg.pipeline.mapping.SectionBuilder`, as :func:`map_network` builds them).
    Raises :class:`~trackdeg.io.problems.InputError` (every problem with file, row and column)
    before anything is computed or written.
    """
    t0 = time.perf_counter()
    profiles: dict[tuple[str, str], TrackProfileData] = {}
    profile_s = [0.0]

    def keep_profile(prof: TrackProfile, analysis: TrackAnalysis, ops: TrackOperations | None) -> None:
        t = time.perf_counter()
        profiles[prof.key] = track_profile_data(prof, analysis, ops)
        profile_s[0] += time.perf_counter() - t

    if mapper is not None and (n1 is None or n3 is None):
        keys: list[tuple] = []
        kept: list[tuple[TrackAnalysis, TrackOperations | None]] = []

        def record(ratios: list[float], speed: float, wheel: Any, rail: Any, nominal: Any,
                   sleeper_spacing: float) -> tuple[int, int]:
            keys.append(network_lengths_key(rail, nominal, ratios, wheel, speed, sleeper_spacing=sleeper_spacing))
            return 2, 3  # placeholder lengths: these sections are thrown away

        def keep(prof: TrackProfile, analysis: TrackAnalysis, ops: TrackOperations | None) -> None:
            kept.append((analysis, ops))
            keep_profile(prof, analysis, ops)

        scanned = map_network(profile_path, operations_path, mode=mode, half_window=half_window,
                              threshold=threshold, merge_gap=merge_gap, lengths=record, on_track=keep)
        prime_network_lengths(keys, mapper)
        builder = SectionBuilder(mode=mode, n1=n1, n3=n3)
        network = replace(scanned, sections=[s for analysis, ops in kept for s in builder.sections(analysis, ops)])
        del kept
    else:
        network = map_network(profile_path, operations_path, mode=mode, half_window=half_window,
                              threshold=threshold, merge_gap=merge_gap, n1=n1, n3=n3, on_track=keep_profile)
    t2 = time.perf_counter()
    t1 = t2 - profile_s[0]
    parameters = {"mode": mode, "half_window": half_window, "threshold": threshold,
                  "merge_gap": merge_gap, "n1": n1, "n3": n3,
                  "harmonics": PIPELINE_SOLVER_SETTINGS.harmonics,
                  "tolerance": PIPELINE_SOLVER_SETTINGS.tolerance}
    hashes = {"profile": file_sha256(profile_path), "operations": file_sha256(operations_path)}
    return MappedNetwork(network, profiles, hashes, parameters,
                         {"map_s": t1 - t0, "profiles_s": t2 - t1})


# --------------------------------------------------------------------------------------
# Step 2: evaluate
# --------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EvaluationOutcome:
    """One section under one traffic class: the store's evaluation fields plus the histories
    the recordings replay. Every sequence is in the direction of travel (index 0 = first
    support of N1).

    The profiles and histories are read-only numpy arrays, not tuples of Python floats: a
    1,000 km network holds ~10,000 outcomes at once, and 770 boxed floats each cost ~19 kB
    more than the same values in an array. Equality compares the arrays' values (and treats
    a field as equal to itself, NaN included, as tuple equality does); outcomes are not
    hashable.

    Attributes
    ----------
    section_key : str
        :attr:`trackdeg.network.sections.Section.key` (= the store's hotspot key).
    traffic : str
    speed_kmh, unsprung_mass_kg, wheel_load_kN, axles_per_day : float
        The traffic class [km/h, kg, kN, 1/d].
    rms_J, mdd_J, rms_dd_J, dd_degraded_J, uniform_energy_J : float
        Indicators of §3.3 in [1] (:class:`trackdeg.core.model.Result`) [J per axle passage].
    mdd_index : int
        Support i of the MDD: the largest |E_{i+1} - E_i| lies between supports i and i+1.
    converged : bool
    error_estimate : float
        The solver's estimated relative error [-].
    sleepers : ndarray of int64
        Sleeper number of each support (the nominal N1/N3 supports of an idealised section
        are numbered as the real sleepers at their position).
    chainage_m : ndarray of float64
        Chainage of each support [m].
    energy_J : ndarray of float64
        E_i [J].
    dd_J : ndarray of float64
        DD_i = E_{i+1} - E_i per support [J] (Eq. 45, with E_N = E_0: the store's
        per-support DD profile; its largest magnitude inside the period is ``mdd_J``).
    contact_force_time_s, contact_force_N : ndarray of float64
        Contact force over one period [s, N] (negative = compression).
    history_time_s : ndarray of float64
        Time relative to the wheel passing the degraded support [s].
    rail_displacement_m, sleeper_displacement_m : ndarray of float64
        Rail and sleeper displacement at the softest degraded support [m], positive down.
    degraded_index : int
        Index of that support in the profile lists.
    solve_s : float
        Wall time of the solve [s].
    """

    section_key: str
    traffic: str
    speed_kmh: float
    unsprung_mass_kg: float
    wheel_load_kN: float
    axles_per_day: float
    rms_J: float
    mdd_J: float
    mdd_index: int
    rms_dd_J: float
    dd_degraded_J: float
    uniform_energy_J: float
    converged: bool
    error_estimate: float
    sleepers: np.ndarray
    chainage_m: np.ndarray
    energy_J: np.ndarray
    dd_J: np.ndarray
    contact_force_time_s: np.ndarray
    contact_force_N: np.ndarray
    history_time_s: np.ndarray
    rail_displacement_m: np.ndarray
    sleeper_displacement_m: np.ndarray
    degraded_index: int
    solve_s: float = 0.0

    def __post_init__(self) -> None:
        for name in _OUTCOME_ARRAYS:
            dtype = np.int64 if name == "sleepers" else np.float64
            arr = np.array(getattr(self, name), dtype=dtype)  # an own copy
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EvaluationOutcome):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name)) if f.name in _OUTCOME_ARRAYS
            else _same(getattr(self, f.name), getattr(other, f.name))
            for f in fields(self))

    __hash__ = None  # type: ignore[assignment]  # equal by value, holds arrays: not hashable

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        # through __init__, so an unpickled outcome's arrays are read-only again
        return (type(self), tuple(getattr(self, f.name) for f in fields(self)))


def _same(a: Any, b: Any) -> bool:
    """``a is b or a == b`` (the identity-first rule of tuple and dataclass equality: NaN
    equals itself)."""
    return a is b or a == b


#: The array fields of :class:`EvaluationOutcome`.
_OUTCOME_ARRAYS = frozenset({"sleepers", "chainage_m", "energy_J", "dd_J", "contact_force_time_s",
                             "contact_force_N", "history_time_s", "rail_displacement_m",
                             "sleeper_displacement_m"})


def section_positions(section: Section) -> tuple[tuple[int, ...], tuple[float, ...]]:
    """Sleeper numbers and chainages [m] of the section's supports, in the direction of travel.

    ``up``: support i sits at sleeper ``first_sleeper - n1 + i``; ``down``: at
    ``last_sleeper + n1 - i``; chainage from the hotspot's end in the travel direction, one
    design sleeper spacing per support.
    """
    h = section.hotspot
    spacing = section.track.sleeper_spacing
    n = section.track.n_supports
    offsets = np.arange(n) - section.n1
    if section.direction == "down":
        sleepers = h.last_sleeper - offsets
        chainage = h.chainage_end - offsets * spacing
    else:
        sleepers = h.first_sleeper + offsets
        chainage = h.chainage + offsets * spacing
    return tuple(int(s) for s in sleepers), tuple(round(float(c), 6) for c in chainage)


def lengthened_section(section: Section, traffic: TrafficClass) -> Section | None:
    """An ``idealised`` section whose period is too short (§3.2) under ``traffic``, with N1/N3
    chosen again for that class (:func:`trackdeg.core.model.network_section_lengths`, at least 1.5x
    the old ones if the calibration agrees with them) by adding nominal supports at both ends;
    None for ``measured`` sections (their ends are measured, not nominal, supports)."""
    t = section.track
    if section.mode != "idealised" or not t.degraded or t.reference.ballast_stiffness <= 0:
        return None
    ref = t.reference
    ratios = [t.supports[i].ballast_stiffness / ref.ballast_stiffness for i in t.degraded]
    n1, n3 = network_section_lengths(t.rail, ref, ratios, traffic.wheel, traffic.speed,
                                     sleeper_spacing=t.sleeper_spacing)
    n1, n3 = max(n1, section.n1), max(n3, section.n3)
    if (n1, n3) == (section.n1, section.n3):
        n1, n3 = math.ceil(1.5 * n1), math.ceil(1.5 * n3)
    supports = (ref,) * (n1 - section.n1) + t.supports + (ref,) * (n3 - section.n3)
    track = Track(t.rail, t.sleeper_spacing, supports, ref, tuple(i + n1 - section.n1 for i in t.degraded))
    return replace(section, n1=n1, n3=n3, track=track)


def evaluate_section(section: Section, traffic: TrafficClass,
                     settings: SolverSettings = PIPELINE_SOLVER_SETTINGS) -> EvaluationOutcome:
    """Step 2, the unit of work: solve one section under one traffic class.

    Pure: the inputs are frozen dataclasses, the output is picklable and depends on nothing
    but the inputs (and :data:`trackdeg.core.model.SOLVER_VERSION`). Single-threaded BLAS is the
    caller's business (``OPENBLAS_NUM_THREADS=1``).
    """
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # the outcome carries converged/error_estimate into the store; no warning per solve
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = solve(section.track, traffic.wheel, traffic.speed, settings)
        end_dev = result.settings.get("end_deviation")
        if end_dev is not None and end_dev > settings.tolerance:
            # lengths chosen for the fastest class can be short for another class (the wake is
            # longest near the wheel/track resonance, not always at the top speed)
            longer = lengthened_section(section, traffic)
            if longer is not None:
                section = longer
                result = solve(section.track, traffic.wheel, traffic.speed, settings)
    elapsed = time.perf_counter() - t0
    sleepers, chainage = section_positions(section)
    degraded = section.track.degraded
    if degraded:
        k = section.track.support_array("ballast_stiffness")
        j = min(degraded, key=lambda i: (k[i], i))  # the softest degraded support
    else:
        j = 0
    energy = np.asarray(result.energy, dtype=float)
    dd_deg = result.dd_degraded if math.isfinite(result.dd_degraded) else 0.0
    return EvaluationOutcome(
        section_key=section.key,
        traffic=traffic.name,
        speed_kmh=traffic.speed * _KMH_PER_M_S,  # m/s -> km/h
        unsprung_mass_kg=traffic.unsprung_mass,
        wheel_load_kN=traffic.wheel_load / _N_PER_KN,  # N -> kN
        axles_per_day=traffic.axles_per_day,
        rms_J=float(result.rms),
        mdd_J=float(result.mdd),
        mdd_index=int(result.mdd_index),
        rms_dd_J=float(result.rms_dd),
        dd_degraded_J=float(dd_deg),
        uniform_energy_J=float(result.uniform_energy),
        converged=bool(result.converged),
        error_estimate=float(result.error_estimate),
        sleepers=sleepers,
        chainage_m=chainage,
        energy_J=energy,
        # DD_i = E_{i+1} - E_i (Eq. 45), with E_N = E_0: the period repeats, so the last support's
        # difference is to the first support of the next period
        dd_J=np.roll(energy, -1) - energy,
        contact_force_time_s=result.contact_force_time,
        contact_force_N=result.contact_force,
        history_time_s=result.history_time,
        rail_displacement_m=np.asarray(result.rail_displacement)[j],
        sleeper_displacement_m=np.asarray(result.sleeper_displacement)[j],
        degraded_index=int(j),
        solve_s=elapsed,
    )


def evaluation_jobs(mapped: MappedNetwork) -> list[tuple[Section, TrafficClass]]:
    """Every (section, traffic class) pair of the network: each section under every class
    that runs on its track, in section order then the operations file's class order."""
    jobs: list[tuple[Section, TrafficClass]] = []
    for section in mapped.sections:
        ops = mapped.network.operations.get((section.hotspot.line_id, section.hotspot.track))
        for traffic in ops.traffic if ops is not None else ():
            jobs.append((section, traffic))
    return jobs


def evaluation_cache_key(section: Section, traffic: TrafficClass,
                         settings: SolverSettings = PIPELINE_SOLVER_SETTINGS) -> str:
    """SHA-256 (hex) of everything a solve's result depends on: the section's key and model
    content (rail, spacing, every support, degraded indices), the traffic class, the solver
    version and settings. Dataclass ``repr`` of floats round-trips exactly, so equal content
    gives an equal key in any process."""
    payload = "\n".join([
        section.key,
        repr(section.track),
        repr(traffic),
        f"solver={SOLVER_VERSION}",
        repr(settings),
    ])
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def _solve_job(job: tuple[Section, TrafficClass]) -> EvaluationOutcome:
    return evaluate_section(job[0], job[1])


def solve_all(jobs: Sequence[tuple[Section, TrafficClass]], *, n_jobs: int = 1,
              dask_address: str | Any | None = None,
              progress: Callable[[int], None] | None = None) -> list[EvaluationOutcome]:
    """:func:`evaluate_section` of every job, in order: serially, over ``n_jobs`` local
    processes (:func:`trackdeg.pipeline.executors.parallel_map`), or on the Dask cluster at
    ``dask_address`` (an address string or a ``distributed.Client``/cluster)."""
    if dask_address is not None:
        return _solve_on_dask(jobs, dask_address, progress)
    from trackdeg.pipeline.executors import parallel_map

    return parallel_map(_solve_job, list(jobs), n_jobs, progress)


_POOL: Any = None
_POOL_LOCK = threading.Lock()


def _local_pool(workers: int) -> Any:
    """One process pool per flow process, shared by every batch task (created under a lock:
    the flow's task threads ask for it concurrently). Workers come from a ``forkserver``:
    forking the flow's own multi-threaded process (Prefect runs threads) is not safe,
    spawning per batch is slow."""
    global _POOL
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from trackdeg.pipeline.executors import _init_worker

    with _POOL_LOCK:
        if _POOL is None or _POOL._max_workers != workers:
            if _POOL is not None:
                _POOL.shutdown()
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(["trackdeg.pipeline.steps"])
            _POOL = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker)
        return _POOL


def release_local_pool() -> None:
    """Shut the shared pool's worker processes down (after a run's last solve: on a 1,000 km
    network they hold ~300 MB each); the next :func:`local_mapper`/:func:`solve_batch` call
    starts a new pool (~1 s)."""
    global _POOL
    with _POOL_LOCK:
        if _POOL is not None:
            _POOL.shutdown()
            _POOL = None


atexit.register(release_local_pool)


def local_mapper(n_jobs: int) -> Callable[..., list[Any]]:
    """``mapper(func, items)`` over this process's shared pool of ``n_jobs`` workers."""

    def mapper(func: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        items = list(items)
        if n_jobs <= 1 or len(items) <= 1:
            return [func(x) for x in items]
        return list(_local_pool(n_jobs).map(func, items, chunksize=max(1, len(items) // (4 * n_jobs))))

    return mapper


@contextmanager
def dask_client(address: Any) -> Iterator[Any]:
    """A ``distributed.Client`` for ``address``: the one given (left open) or a new one (closed after)."""
    from distributed import Client

    if isinstance(address, Client):
        yield address
        return
    client = Client(address)
    try:
        yield client
    finally:
        client.close()


#: Items per Dask task in :func:`dask_mapper` (N1/N3 calibrations: ~50 ms each; Dask's client
#: spends ~2-3 ms of CPU per task, which on a small machine competes with the workers).
DASK_MAP_BATCH_SIZE = 4


def _apply_all(func: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
    return [func(x) for x in items]


def dask_mapper(address: Any, batch_size: int = DASK_MAP_BATCH_SIZE) -> Callable[..., list[Any]]:
    """``mapper(func, items)`` on a Dask cluster (an address or a ``distributed.Client``), in
    tasks of ``batch_size`` items; results in the items' order."""
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")

    def mapper(func: Callable[[Any], Any], items: Sequence[Any]) -> list[Any]:
        items = list(items)
        if not items:
            return []
        batches = [items[i:i + batch_size] for i in range(0, len(items), batch_size)]
        with dask_client(address) as client:
            futures = client.map(functools.partial(_apply_all, func), batches, pure=False)
            try:
                results = client.gather(futures)
            finally:
                client.cancel(futures)
        return [r for batch in results for r in batch]

    return mapper


def solve_batch(jobs: Sequence[tuple[Section, TrafficClass]], n_jobs: int = 1) -> list[EvaluationOutcome]:
    """:func:`evaluate_section` of every job, in order, over ``n_jobs`` worker processes of a
    pool that lives as long as this process (the flow's batch tasks share it)."""
    jobs = list(jobs)
    if n_jobs <= 1 or len(jobs) <= 1:
        return [_solve_job(j) for j in jobs]
    chunk = max(1, len(jobs) // (4 * n_jobs))
    return list(_local_pool(n_jobs).map(_solve_job, jobs, chunksize=chunk))


#: Solves per Dask task, at least: Dask's per-task cost (scheduling, a round trip, the
#: section's pickle: ~1-3 ms, and ~5 ms of the client's and scheduler's CPU) is a tenth of a
#: solve. Above that, tasks are sized to give each worker DASK_TASKS_PER_WORKER of them
#: (at most DASK_MAX_BATCH_SIZE solves each): enough to balance, few enough that the client
#: and scheduler, which share the machine with the workers on a LocalCluster, stay idle.
#: Measured on the 100 km network (965 solves, 2 workers): batches of 8 / 16 / 32 took 7.6 /
#: 7.4 / 7.2 s with 0.80 / 0.65 / 0.50 s of client CPU.
DASK_BATCH_SIZE = 8
DASK_MAX_BATCH_SIZE = 64
DASK_TASKS_PER_WORKER = 16


def dask_batch_size(n_jobs: int, n_workers: int) -> int:
    """Solves per Dask task for ``n_jobs`` solves on ``n_workers`` worker threads."""
    per_task = -(-n_jobs // (DASK_TASKS_PER_WORKER * max(1, n_workers)))  # ceil
    return max(DASK_BATCH_SIZE, min(DASK_MAX_BATCH_SIZE, per_task))


def _solve_jobs(batch: list[tuple[Section, TrafficClass]]) -> list[EvaluationOutcome]:
    return [_solve_job(j) for j in batch]


def _solve_on_dask(jobs: Sequence[tuple[Section, TrafficClass]], address: str | Any,
                   progress: Callable[[int], None] | None,
                   batch_size: int | None = None) -> list[EvaluationOutcome]:
    from distributed import as_completed

    jobs = list(jobs)
    with dask_client(address) as client:
        if batch_size is None:
            client.wait_for_workers(1)  # a cluster still starting up: size the batches for what is there
            batch_size = dask_batch_size(len(jobs), sum(client.nthreads().values()))
        batches = [jobs[i:i + batch_size] for i in range(0, len(jobs), batch_size)]
        futures = client.map(_solve_jobs, batches, pure=False)
        try:
            index = {f.key: i for i, f in enumerate(futures)}
            out: list[list[EvaluationOutcome] | None] = [None] * len(futures)
            for fut in as_completed(futures):
                i = index[fut.key]
                out[i] = fut.result()
                if progress:
                    progress(len(batches[i]))
        finally:
            client.cancel(futures)  # on an error, the rest of the run's solves are not wanted either
    return [o for batch in out if batch is not None for o in batch]


# --------------------------------------------------------------------------------------
# Step 3: store inputs
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class StoreInputs:
    """The arguments of :func:`trackdeg.store.write_run` (besides the URL)."""

    run: Any
    tracks: list[Any]
    hotspots: list[Any]
    evaluations: list[Any]


def assemble_store_inputs(mapped: MappedNetwork, outcomes: Iterable[EvaluationOutcome], *,
                          started_at: datetime | None = None, timings: dict[str, float] | None = None,
                          label: str | None = None) -> StoreInputs:
    """Step 3: the store's :class:`~trackdeg.store.RunInput`, track, hotspot and evaluation
    inputs. The run key depends on the files' hashes, the parameters and the solver version."""
    from trackdeg.store import EvaluationInput, HotspotInput, RunInput, TrackSummaryInput

    run = RunInput(input_hashes=mapped.input_hashes, parameters=mapped.parameters,
                   solver_version=SOLVER_VERSION, started_at=started_at,
                   finished_at=datetime.now(UTC), timings=timings or {}, label=label)
    tracks = []
    for summary in mapped.network.summaries:
        d = summary.to_dict()
        prof = mapped.profiles.get((summary.line_id, summary.track))
        tracks.append(TrackSummaryInput(
            line_id=d["line_id"], track=d["track"], length_m=d["length_m"], n_sleepers=d["n_sleepers"],
            stiffness_mean_MN_per_m=d["stiffness_mean_MN_per_m"], stiffness_cov=d["stiffness_cov"],
            share_degraded=d["share_degraded"],
            profile_chainage_m=prof.chainage_m if prof else (),
            profile_stiffness_MN_per_m=prof.stiffness_MN_per_m if prof else ()))
    hotspots = []
    for s in mapped.sections:
        h = s.hotspot
        hotspots.append(HotspotInput(
            key=s.key, line_id=h.line_id, track=h.track, first_sleeper=h.first_sleeper,
            last_sleeper=h.last_sleeper, chainage_m=h.chainage, n1=s.n1, n2=h.n_degraded, n3=s.n3,
            r_values=h.r, baseline_stiffness_MN_per_m=h.baseline / _N_PER_M_PER_MN_PER_M,  # N/m -> MN/m
            direction=s.direction))  # type: ignore[arg-type]
    evaluations = [EvaluationInput(
        hotspot=o.section_key, traffic=o.traffic, speed_kmh=o.speed_kmh, unsprung_mass_kg=o.unsprung_mass_kg,
        wheel_load_kN=o.wheel_load_kN, axles_per_day=o.axles_per_day, rms_J=o.rms_J, mdd_J=o.mdd_J,
        mdd_index=o.mdd_index, rms_dd_J=o.rms_dd_J, dd_degraded_J=o.dd_degraded_J,
        uniform_energy_J=o.uniform_energy_J, converged=o.converged,
        achieved_tolerance=o.error_estimate if math.isfinite(o.error_estimate) else 0.0,
        sleepers=o.sleepers, chainage_m=o.chainage_m, energy_J=o.energy_J, dd_J=o.dd_J)
        for o in outcomes]
    return StoreInputs(run, tracks, hotspots, evaluations)


def write_store(url: str | None, inputs: StoreInputs) -> Any:
    """Write one run (atomic, idempotent by run key); returns :class:`~trackdeg.store.RunOutcome`."""
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store import write_run

    return write_run(resolve_db_url(url), inputs.run, inputs.tracks, inputs.hotspots, inputs.evaluations)


# --------------------------------------------------------------------------------------
# Step 4: recordings
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RecordingPaths:
    """Where a run's recordings are (after :func:`publish_recordings`)."""

    mcap: Path
    rrd: Path


def store_hotspot_ids(url: str | None, run_id: int) -> dict[str, int]:
    """Hotspot key -> the store's hotspot id, for run ``run_id`` (names the recordings' channels)."""
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store import hotspots

    frame = hotspots(resolve_db_url(url), run=run_id)
    return {str(k): int(i) for k, i in zip(frame["hotspot_key"], frame["hotspot_id"], strict=True)}


def build_recordings(mapped: MappedNetwork, outcomes: Sequence[EvaluationOutcome], store_inputs: StoreInputs,
                     run_id: int, run_key: str, staging_dir: str | Path,
                     hotspot_ids: dict[str, int] | None = None, *,
                     dask_address: str | Any | None = None) -> RecordingPaths:
    """Step 4: write ``run-<id>.mcap`` and ``run-<id>.rrd`` (:mod:`trackdeg.io.recordings`) into
    ``staging_dir`` (a temporary folder; :func:`publish_recordings` moves them to the output
    folder). ``hotspot_ids``: key -> store id (:func:`store_hotspot_ids`), so the channels
    ``/hotspot/<id>/...`` carry the store's ids.

    With ``dask_address`` (an address or a ``distributed.Client``), the MCAP file is written on
    a worker of that cluster (its workers are idle once the solves are done; its bytes come
    back) while this process writes the Rerun file: the two then take the time of the longer
    one. The files are the same either way.
    """
    from trackdeg.io import recordings as rec
    summary, tracks, evaluations = rec.from_pipeline(mapped, outcomes, store_inputs, run_id=run_id,
                                                     run_key=run_key, hotspot_ids=hotspot_ids)
    mcap, rrd = rec.recording_paths(staging_dir, run_id)
    if dask_address is None:
        rec.write_mcap(mcap, summary, tracks, evaluations)
        rec.write_rrd(rrd, summary, tracks, evaluations)
        return RecordingPaths(mcap, rrd)
    with dask_client(dask_address) as client:
        # one pickled blob, scattered as one piece: Dask's own serialisation frames each of the
        # records' thousands of small arrays (0.40-0.56 s for the 100 km network, 0.05-0.19 s so)
        blob = pickle.dumps((summary, tracks, evaluations), protocol=pickle.HIGHEST_PROTOCOL)
        (records,) = client.scatter([blob], hash=False)
        del blob
        future = client.submit(_mcap_bytes, records, pure=False)
        try:
            rec.write_rrd(rrd, summary, tracks, evaluations)
            try:
                data = future.result()
            except Exception as err:  # a lost worker, a broken connection: the file is still wanted
                warnings.warn(f"MCAP on the Dask cluster failed ({type(err).__name__}: {err}); "
                              "writing it in this process", RuntimeWarning, stacklevel=2)
                rec.write_mcap(mcap, summary, tracks, evaluations)
            else:
                rec.write_file_atomically(mcap, data)
        finally:
            client.cancel([future, records])
    return RecordingPaths(mcap, rrd)


def _mcap_bytes(records: bytes) -> bytes:
    """The MCAP bytes of the pickled ``(summary, tracks, evaluations)`` (on a Dask worker)."""
    from trackdeg.io.recordings import mcap_bytes

    return mcap_bytes(*pickle.loads(records))


def staging_dir_for(out_dir: str | Path) -> Path:
    """A new, empty temporary folder beside ``out_dir`` (same file system, so moving is a
    rename); ``out_dir`` itself is not created or touched."""
    out = Path(out_dir).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{out.name}.staging-", dir=out.parent))


def publish_recordings(paths: RecordingPaths, out_dir: str | Path) -> RecordingPaths:
    """Move the staged recordings into ``out_dir`` (created if needed; ``Path.replace`` per
    file, a rename on the same file system) and remove the staging folder."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    moved = []
    for p in (paths.mcap, paths.rrd):
        target = out / p.name
        p.replace(target)
        moved.append(target)
    shutil.rmtree(paths.mcap.parent, ignore_errors=True)
    return RecordingPaths(moved[0], moved[1])


# --------------------------------------------------------------------------------------
# Step 5: everything
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class NetworkResult:
    """The result of one run.

    Attributes
    ----------
    run_id : int
    run_key : str
    created : bool
        False if the store already held this run (same inputs, parameters, solver version).
    n_sections, n_evaluations : int
    ranking : list of dict
        The top hotspots (store ranking columns: rank, hotspot, line_id, track, score_J_per_year, ...).
    recordings : RecordingPaths or None
    timings : dict
        Seconds per step: ``map_s``, ``profiles_s``, ``solve_s``, ``store_s``, ``recordings_s``, ``total_s``.
    line_summary : list of dict
        Per line: tracks, length, hotspots, summed score [J/yr].
    """

    run_id: int
    run_key: str
    created: bool
    n_sections: int
    n_evaluations: int
    ranking: list[dict[str, Any]]
    recordings: RecordingPaths | None
    timings: dict[str, float]
    line_summary: list[dict[str, Any]] = field(default_factory=list)


def top_hotspots(store_inputs: StoreInputs, top: int = TOP_N) -> list[dict[str, Any]]:
    """The ``top`` highest-ranked hotspots as the store ranks them (:func:`trackdeg.store.write.rank`)."""
    from trackdeg.store.write import rank

    by_key = {h.key: h for h in store_inputs.hotspots}
    rows = []
    for s in rank(store_inputs.hotspots, store_inputs.evaluations)[:top]:
        h = by_key[s.hotspot]
        rows.append({"rank": s.rank, "hotspot": s.hotspot, "line_id": s.line_id, "track": s.track,
                     "direction": h.direction, "chainage_m": h.chainage_m, "first_sleeper": h.first_sleeper,
                     "last_sleeper": h.last_sleeper, "n_degraded": h.n2, "min_r": h.min_r,
                     "worst_traffic": s.worst_traffic, "worst_mdd_J": s.worst_mdd_J,
                     "score_J_per_year": s.score_J_per_year})
    return rows


def line_summary(store_inputs: StoreInputs) -> list[dict[str, Any]]:
    """Per line: number of tracks, length [km], hotspot sections and summed score [J/yr]."""
    from trackdeg.store.write import rank

    lines: dict[str, dict[str, Any]] = {}
    for t in store_inputs.tracks:
        row = lines.setdefault(t.line_id, {"line_id": t.line_id, "tracks": 0, "length_km": 0.0,
                                           "hotspots": 0, "score_J_per_year": 0.0})
        row["tracks"] += 1
        row["length_km"] += t.length_m / 1e3  # m -> km
    for s in rank(store_inputs.hotspots, store_inputs.evaluations):
        lines[s.line_id]["hotspots"] += 1
        lines[s.line_id]["score_J_per_year"] += s.score_J_per_year
    return sorted(lines.values(), key=lambda r: r["line_id"])


def evaluate_network(profile: str | Path, operations: str | Path, db_url: str | None = None,
                     out_dir: str | Path = "out", *, jobs: int = 1, dask_address: str | Any | None = None,
                     recordings: bool = True, progress: Callable[[int], None] | None = None,
                     on_total: Callable[[int], None] | None = None, label: str | None = None,
                     **mapping: Any) -> NetworkResult:
    """The whole run without an orchestrator: map, solve (``jobs`` local processes or the Dask
    cluster at ``dask_address``), store, record.

    Parameters
    ----------
    profile, operations : path
        The measurement files (``docs/INPUT.md``).
    db_url : str, optional
        Store URL; default :func:`trackdeg.io.settings.resolve_db_url`.
    out_dir : path
        Folder for ``run-<id>.mcap`` / ``.rrd``.
    jobs : int
        Local solver processes.
    dask_address : str or distributed.Client, optional
        Run the N1/N3 calibrations and the solves on this Dask cluster instead, and write the
        MCAP file on one of its workers (:func:`build_recordings`).
    recordings : bool
        Write the MCAP and Rerun files.
    progress, on_total : callable, optional
        ``progress(n_done_now)`` after each solve; ``on_total(n)`` once the count is known.
    label : str, optional
        Free text stored with the run.
    **mapping
        ``mode``, ``half_window``, ``threshold``, ``merge_gap``, ``n1``, ``n3`` of
        :func:`load_and_map` (anything else is a TypeError there).
    """
    started = datetime.now(UTC)
    t0 = time.perf_counter()
    # the N1/N3 calibrations are independent: on the cluster or the local processes too
    mapper = dask_mapper(dask_address) if dask_address is not None else local_mapper(jobs)
    mapped = load_and_map(profile, operations, mapper=mapper, **mapping)
    jobs_list = evaluation_jobs(mapped)
    if on_total:
        on_total(len(jobs_list))
    t1 = time.perf_counter()
    outcomes = solve_all(jobs_list, n_jobs=jobs, dask_address=dask_address, progress=progress)
    release_local_pool()  # the calibration workers: not needed for the store and recordings
    t2 = time.perf_counter()
    timings = {**mapped.timings, "solve_s": t2 - t1}
    inputs = assemble_store_inputs(mapped, outcomes, started_at=started, timings=timings, label=label)
    outcome = write_store(db_url, inputs)
    t3 = time.perf_counter()
    timings["store_s"] = t3 - t2
    paths = None
    if recordings:
        staging = staging_dir_for(out_dir)
        try:
            ids = store_hotspot_ids(db_url, outcome.run_id)
            staged = build_recordings(mapped, outcomes, inputs, outcome.run_id, outcome.run_key, staging, ids,
                                      dask_address=dask_address)
            paths = publish_recordings(staged, out_dir)
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    timings["recordings_s"] = time.perf_counter() - t3
    timings["total_s"] = time.perf_counter() - t0
    return NetworkResult(outcome.run_id, outcome.run_key, outcome.created, len(mapped.sections),
                         len(outcomes), top_hotspots(inputs), paths, timings, line_summary(inputs))
