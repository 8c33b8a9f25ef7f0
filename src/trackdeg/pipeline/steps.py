"""The network ranking pipeline's steps, as plain functions (no orchestrator inside).

One run takes a network's two measurement files to a ranked, stored, replayable result, in
fixed steps (the ``ModelChain`` pattern of pvlib); :func:`trackdeg.pipeline.orchestrator.evaluate_network`
is the one place that sequences them, and the Prefect flow (:mod:`trackdeg.orchestration.flow`)
hands it task-wrapped versions of the same functions:

1. :func:`load_and_map` — validate and ingest both files and map every track's hotspots to
   model sections (:func:`trackdeg.pipeline.mapping.map_network`), plus a decimated stiffness
   profile per track for the store and the recordings;
2. :func:`trackdeg.pipeline.jobs.job_pieces` + :func:`evaluate_section` — one solve per section x traffic class
   of the section's track. :func:`evaluate_section` is pure, with picklable inputs and
   output (:class:`~trackdeg.network.evaluation.Evaluation`): it is the unit a Prefect task
   maps over, a Dask worker runs, or a process pool calls (:func:`solve_all`,
   :func:`solve_batch`; where they run is :mod:`trackdeg.pipeline.executors`' business);
3. :func:`assemble_store_inputs`, :func:`rank_run` (the run's one ranking) and
   :func:`write_store`;
4. :func:`record_run` — MCAP and Rerun files (:mod:`trackdeg.io.recordings`), staged and
   published (:func:`build_recordings`, :func:`publish_recordings`).

Sections are built for the track's fastest traffic class (N1/N3 calibrated for the longest
downstream wake, see :mod:`trackdeg.network.sections`); every other class of the track is
evaluated on the same section at its own speed and wheel. The period is therefore at least as
long as the slower classes need, which only costs solve time.

Failure rules: the store and the output folder are checked before any work
(:mod:`trackdeg.pipeline.preflight`); the store is written in one transaction
(:func:`trackdeg.store.write_run`), and recordings are written into a hidden staging folder
*inside* ``out_dir`` (so publishing them is a rename on one file system, whatever ``out_dir``
is mounted on: :mod:`trackdeg.pipeline.outdir`) only after the store write succeeded, so a run
that fails before or in the store write leaves both as they were. The recordings need the
store's run and hotspot ids, so they come after it: if writing them fails, the (complete,
correct) run stays stored and ``out_dir`` holds no partial file; a re-run finds the run by its
key (``created=False``), writes the recordings and removes the staging folders of dead runs.

Units: SI inside (m, m/s, N, J); the store's and recordings' field names carry their units
(km/h, kN, MN/m), converted with the factors of :mod:`trackdeg.units` where it happens.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import inspect
import math
import shutil
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace
from datetime import UTC, date, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from trackdeg.core import SOLVER_VERSION, SolverSettings
from trackdeg.core.params import NOMINAL_SLEEPER_SPACING
from trackdeg.errors import ConvergenceWarning
from trackdeg.io.recordings.records import MAX_PROFILE_POINTS, decimate_indices
from trackdeg.network.evaluation import Evaluation
from trackdeg.network.harmonic_groups import (
    GroupHarmonics,
    checked_solve,
    lengthened_section,
    solve_section,
)
from trackdeg.network.lengths import LengthsKey, network_lengths_key, prime_network_lengths
from trackdeg.network.ranking import HotspotScore
from trackdeg.network.sections import (
    DEFAULT_HALF_WINDOW,
    DEFAULT_MERGE_GAP,
    DEFAULT_THRESHOLD,
    Section,
    TrackAnalysis,
)
from trackdeg.network.types import TrackOperations, TrackProfile, TrafficClass
from trackdeg.pipeline import executors, outdir
from trackdeg.pipeline.harmonics import PIPELINE_SOLVER_SETTINGS, calibrate_harmonics, iter_pair_jobs
from trackdeg.pipeline.harmonics import pair_jobs as pair_jobs  # re-exported: the step functions of one module
from trackdeg.pipeline.mapping import SectionBuilder, map_network
from trackdeg.pipeline.recording_inputs import run_records
from trackdeg.pipeline.results import TOP_N, Job, MappedNetwork, RecordingPaths, StoreInputs, TrackProfileData
from trackdeg.units import KMH_PER_M_PER_S, M_PER_KM, N_PER_KN, N_PER_M_PER_MN_PER_M

if TYPE_CHECKING:
    from trackdeg.store import RunOutcome


#: Placeholder (N1, N3) of the throw-away sections of :func:`load_and_map`'s key-collecting pass.
_PLACEHOLDER_LENGTHS = (2, 3)


# --------------------------------------------------------------------------------------
# Step 1: ingest and map
# --------------------------------------------------------------------------------------
def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of the bytes of ``path``, read in 1 MiB blocks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def track_profile_data(prof: TrackProfile, analysis: TrackAnalysis, ops: TrackOperations | None,
                       max_points: int = MAX_PROFILE_POINTS) -> TrackProfileData:
    """The stiffness, baseline and r profile of one track (a
    :class:`~trackdeg.network.types.TrackProfile` and its :func:`~trackdeg.network.sections.analyse_track`),
    decimated to at most ``max_points`` sleepers, each block's softest
    (:func:`trackdeg.io.recordings.decimate_indices`). Stiffness in [MN/m], chainage in [m]."""
    k = prof.ballast_stiffness
    step, idx = decimate_indices(k, max_points)
    return TrackProfileData(
        line_id=prof.line_id, track=prof.track, step=step,
        sleeper=tuple(int(s) for s in prof.sleeper[idx]),
        chainage_m=tuple(float(x) for x in prof.chainage[idx]),
        stiffness_MN_per_m=tuple(float(x) / N_PER_M_PER_MN_PER_M for x in k[idx]),  # N/m -> MN/m
        baseline_MN_per_m=tuple(float(x) / N_PER_M_PER_MN_PER_M for x in analysis.baseline[idx]),
        r=tuple(float(x) for x in analysis.r[idx]),
        sleeper_spacing_m=ops.sleeper_spacing if ops is not None else NOMINAL_SLEEPER_SPACING,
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
                 n3: int | None = None, mapper: Callable[..., Iterable[Any]] | None = None,
                 spill_dir: str | Path | None = None) -> MappedNetwork:
    """Step 1: validate, ingest and map both files to sections, in one pass over the files.

    With N1/N3 left to the calibration and a ``mapper``, the pass builds throw-away sections
    only to collect every hotspot's calibration key, and keeps each track's analysis; the keys
    are calibrated with ``mapper(func, keys)`` (a process pool's or a Dask client's map: they are
    independent, :mod:`trackdeg.pipeline.executors`), then the sections are built from the kept
    analyses with the calibrated lengths (:class:`~trackdeg.pipeline.mapping.SectionBuilder`, as
    :func:`~trackdeg.pipeline.mapping.map_network` builds them).

    With ``spill_dir`` (a :class:`~trackdeg.pipeline.spill.SpillFolder`'s path) everything that
    grows with the network — the sections, the kept analyses, the per-track profiles — goes
    into spills there as the pass streams past, so the memory of the step is one chunk of the
    file, one track and the small per-group tables, whatever the network's size.
    Raises :class:`~trackdeg.errors.InputError` (every problem with file, row and column)
    before anything is computed or written.
    """
    from trackdeg.pipeline.spill import SpilledMapping, new_sequence

    t0 = time.perf_counter()
    profiles: dict[tuple[str, str], TrackProfileData] | SpilledMapping[tuple[str, str], TrackProfileData] = (
        {} if spill_dir is None else SpilledMapping(spill_dir, "profiles"))
    profile_s = [0.0]

    def keep_profile(prof: TrackProfile, analysis: TrackAnalysis, ops: TrackOperations | None) -> None:
        t = time.perf_counter()
        profiles[prof.key] = track_profile_data(prof, analysis, ops)
        profile_s[0] += time.perf_counter() - t

    if mapper is not None and (n1 is None or n3 is None):
        keys: list[LengthsKey] = []
        kept = new_sequence(spill_dir, "analyses")  # (analysis, operations) per track

        def record(ratios: list[float], speed: float, wheel: Any, rail: Any, nominal: Any,
                   sleeper_spacing: float) -> tuple[int, int]:
            keys.append(network_lengths_key(rail, nominal, ratios, wheel, speed, sleeper_spacing=sleeper_spacing))
            return _PLACEHOLDER_LENGTHS  # these sections are thrown away

        def keep(prof: TrackProfile, analysis: TrackAnalysis, ops: TrackOperations | None) -> None:
            kept.append((analysis, ops))
            keep_profile(prof, analysis, ops)

        scanned = map_network(profile_path, operations_path, mode=mode, half_window=half_window,
                              threshold=threshold, merge_gap=merge_gap, lengths=record, on_track=keep,
                              spill_dir=spill_dir)
        prime_network_lengths(keys, mapper)
        builder = SectionBuilder(mode=mode, n1=n1, n3=n3)
        sections = new_sequence(spill_dir, "sections")
        for analysis, ops in kept:
            sections.extend(builder.sections(analysis, ops))
        network = replace(scanned, sections=sections)
        del kept
    else:
        network = map_network(profile_path, operations_path, mode=mode, half_window=half_window,
                              threshold=threshold, merge_gap=merge_gap, n1=n1, n3=n3, on_track=keep_profile,
                              spill_dir=spill_dir)
    t2 = time.perf_counter()
    t1 = t2 - profile_s[0]
    harmonics = calibrate_harmonics(iter_pair_jobs(network.sections, network.operations), mapper)
    t3 = time.perf_counter()
    parameters = {"mode": mode, "half_window": half_window, "threshold": threshold,
                  "merge_gap": merge_gap, "n1": n1, "n3": n3,
                  "harmonics": PIPELINE_SOLVER_SETTINGS.harmonics, "harmonics_policy": "group-checked",
                  "tolerance": PIPELINE_SOLVER_SETTINGS.tolerance}
    hashes = {"profile": file_sha256(profile_path), "operations": file_sha256(operations_path)}
    from trackdeg.io.profile_extras import read_profile_extras

    extras = read_profile_extras(profile_path)  # measured_on, coordinates (InputError before any solve)
    return MappedNetwork(network, profiles, hashes, parameters,
                         {"map_s": t1 - t0, "profiles_s": t2 - t1, "harmonics_s": t3 - t2}, harmonics,
                         input_files={"profile": Path(profile_path).name, "operations": Path(operations_path).name},
                         extras=extras)


# --------------------------------------------------------------------------------------
# Step 2: evaluate
# --------------------------------------------------------------------------------------
def section_positions(section: Section) -> tuple[np.ndarray, np.ndarray]:
    """Sleeper numbers and chainages [m] of the section's supports, in the direction of travel.

    ``up``: support i sits at sleeper ``first_sleeper - n1 + i``; ``down``: at
    ``last_sleeper + n1 - i``; chainage from the hotspot's end in the travel direction, one
    design sleeper spacing per support (rounded to 1e-6 m).
    """
    h = section.hotspot
    spacing = section.track.sleeper_spacing
    offsets = np.arange(section.track.n_supports) - section.n1
    if section.direction == "down":
        sleepers = h.last_sleeper - offsets
        chainage = h.chainage_end - offsets * spacing
    else:
        sleepers = h.first_sleeper + offsets
        chainage = h.chainage + offsets * spacing
    return sleepers.astype(np.int64), np.array([round(float(c), 6) for c in chainage])


def evaluate_section(section: Section, traffic: TrafficClass,
                     settings: SolverSettings = PIPELINE_SOLVER_SETTINGS,
                     group: GroupHarmonics | None = None) -> Evaluation:
    """Step 2, the unit of work: solve one section under one traffic class.

    Pure: the inputs are frozen dataclasses, the output is picklable and depends on nothing
    but the inputs (and :data:`trackdeg.core.SOLVER_VERSION`). With ``group`` (the group's
    harmonics of :func:`calibrate_harmonics`) the section is solved at the group's nh with its
    pair estimate, checked, and refined with automatic harmonics where the check fails;
    without it, with automatic harmonics (:func:`trackdeg.network.harmonic_groups.checked_solve`).
    A period too short for this class (its §3.2 end deviation above the tolerance) is solved
    once more on :func:`lengthened_section`. The indicators are those of the solver's result
    (§3.3 in [1]; DD_i = E_{i+1} - E_i, Eq. (45), is :attr:`Evaluation.dd_J`); the histories
    are those of the softest degraded support; ``error_estimate`` is the result's total
    (quadrature + truncation + period [-]) and ``sleeper_harmonics`` its nh. Single-threaded
    BLAS is the caller's business (``OPENBLAS_NUM_THREADS=1``,
    :func:`trackdeg.pipeline.executors.init_worker`).
    """
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # the evaluation carries converged/error_estimate into the store; no warning per solve
        warnings.simplefilter("ignore", ConvergenceWarning)
        solved = checked_solve(section, traffic, settings, group)
    section, result = solved.section, solved.result
    elapsed = time.perf_counter() - t0
    sleepers, chainage = section_positions(section)
    degraded = section.track.degraded
    if degraded:
        k = section.track.support_array("ballast_stiffness")
        j = min(degraded, key=lambda i: (k[i], i))  # the softest degraded support
    else:
        j = 0
    h = section.hotspot
    return Evaluation(
        section_key=section.key, line_id=h.line_id, track=h.track, direction=section.direction,
        first_sleeper=h.first_sleeper, last_sleeper=h.last_sleeper,
        traffic=traffic.name,
        speed_kmh=traffic.speed * KMH_PER_M_PER_S,  # m/s -> km/h
        unsprung_mass_kg=traffic.unsprung_mass,
        wheel_load_kN=traffic.wheel_load / N_PER_KN,  # N -> kN
        axles_per_day=traffic.axles_per_day,
        rms_J=float(result.rms), mdd_J=float(result.mdd), mdd_index=int(result.mdd_index),
        rms_dd_J=float(result.rms_dd),
        dd_degraded_J=float(result.dd_degraded) if math.isfinite(result.dd_degraded) else 0.0,
        uniform_energy_J=float(result.uniform_energy),
        converged=bool(result.converged), error_estimate=float(result.error_estimate),
        sleepers=sleepers, chainage_m=chainage, energy_J=result.energy,
        contact_force_time_s=result.contact_force_time, contact_force_N=result.contact_force,
        history_time_s=result.history_time,
        rail_displacement_m=np.asarray(result.rail_displacement)[j],
        sleeper_displacement_m=np.asarray(result.sleeper_displacement)[j],
        degraded_index=int(j), solve_s=elapsed,
        sleeper_harmonics=int(result.settings["sleeper_harmonics"]),
    )


def evaluate_job(job: Job) -> Evaluation:
    """:func:`evaluate_section` of one ``(section, traffic, group harmonics)`` job (what the
    executors map)."""
    return evaluate_section(job[0], job[1], group=job[2])


def solve_jobs(batch: list[Job]) -> list[Evaluation]:
    """:func:`evaluate_job` of every job of one batch, in order (one Dask task)."""
    return [evaluate_job(j) for j in batch]


def canonical(value: Any) -> str:
    """An exact, process-independent text of ``value`` for hashing: a dataclass as its type
    name and *every* field (so a field added later enters the key by itself), floats as
    ``float.hex`` (exact, also -0.0 and nan), numpy arrays as dtype, shape and the SHA-256 of
    their bytes, tuples/lists/dicts element by element; str, int, bool and None by ``repr``.

    Raises
    ------
    TypeError
        For any other type: a cache key must not silently leave out what it cannot render.
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        inner = ",".join(f"{f.name}={canonical(getattr(value, f.name))}" for f in dataclasses.fields(value))
        return f"{type(value).__qualname__}({inner})"
    if isinstance(value, bool | None | str) or (isinstance(value, int) and not isinstance(value, np.integer)):
        return repr(value)
    if isinstance(value, float | np.floating):
        return float(value).hex()
    if isinstance(value, np.integer):
        return repr(int(value))
    if isinstance(value, np.ndarray):
        data = np.ascontiguousarray(value)
        return f"ndarray[{data.dtype.str}{data.shape}:{hashlib.sha256(data.tobytes()).hexdigest()}]"
    if isinstance(value, tuple | list):
        return "[" + ",".join(canonical(v) for v in value) + "]"
    if isinstance(value, dict):
        items = sorted(value.items(), key=lambda kv: repr(kv[0]))
        return "{" + ",".join(f"{canonical(k)}:{canonical(v)}" for k, v in items) + "}"
    raise TypeError(f"no canonical form for {type(value).__name__} in a cache key")


@functools.cache
def evaluation_code_digest() -> str:
    """SHA-256 of the source of the code between a section and its stored evaluation
    (:func:`evaluate_section`, the check and refinement of
    :func:`~trackdeg.network.harmonic_groups.checked_solve` and :func:`~trackdeg.network.harmonic_groups.
    solve_section`, :func:`lengthened_section`, :func:`section_positions`,
    :class:`~trackdeg.network.evaluation.Evaluation`), so an edit of it invalidates the cache
    even where :data:`trackdeg.core.SOLVER_VERSION` stays (``"no-source"`` where the source is
    not installed)."""
    try:
        text = "".join(inspect.getsource(obj) for obj in (evaluate_section, checked_solve, solve_section,
                                                          lengthened_section, section_positions, Evaluation))
    except (OSError, TypeError):
        return "no-source"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def evaluation_cache_key(section: Section, traffic: TrafficClass,
                         settings: SolverSettings = PIPELINE_SOLVER_SETTINGS,
                         group: GroupHarmonics | None = None) -> str:
    """SHA-256 (hex) of everything that reaches the stored evaluation of ``section`` under
    ``traffic``: the whole section (:func:`canonical`: its hotspot with line, track, sleeper
    numbers, chainages, r and stiffness; direction, mode, N1/N3 and the model track with rail,
    spacing, every support and the degraded indices), the whole traffic class, the solver
    version and settings, the group harmonics of the job (nh and truncation estimate; None:
    automatic), and the evaluation code (:func:`evaluation_code_digest`). A cached
    result therefore equals a fresh solve's; a re-surveyed line (new chainages, new sleeper
    numbers) is solved again."""
    payload = "\n".join([
        f"section={canonical(section)}",
        f"traffic={canonical(traffic)}",
        f"solver={SOLVER_VERSION}",
        f"settings={canonical(settings)}",
        f"harmonics={canonical(group)}",
        f"code={evaluation_code_digest()}",
    ])
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


def solve_all(jobs: Sequence[Job], *, n_jobs: int = 1, dask_address: str | Any | None = None,
              progress: Callable[[int], None] | None = None) -> list[Evaluation]:
    """:func:`evaluate_section` of every job, in order: serially, over ``n_jobs`` local
    processes (:func:`trackdeg.pipeline.executors.parallel_map`), or on the Dask cluster at
    ``dask_address`` (an address string or a ``distributed.Client``/cluster;
    :func:`trackdeg.pipeline.executors.dask_map_batches` of :func:`solve_jobs`)."""
    if dask_address is not None:
        return executors.dask_map_batches(solve_jobs, jobs, dask_address, progress=progress)
    return executors.parallel_map(evaluate_job, list(jobs), n_jobs, progress)


def solve_batch(jobs: Sequence[Job], n_jobs: int = 1) -> list[Evaluation]:
    """:func:`evaluate_section` of every job, in order, over ``n_jobs`` worker processes of
    this process's shared pool (:func:`trackdeg.pipeline.executors.pool_map`; the flow's batch
    tasks share it)."""
    return executors.pool_map(evaluate_job, jobs, n_jobs)


# --------------------------------------------------------------------------------------
# Step 3: store
# --------------------------------------------------------------------------------------
def assemble_store_inputs(mapped: MappedNetwork, evaluations: Iterable[Evaluation], *,
                          started_at: datetime | None = None, timings: dict[str, float] | None = None,
                          label: str | None = None, measured_on: date | None = None,
                          spill_dir: str | Path | None = None) -> StoreInputs:
    """Step 3: the store's :class:`~trackdeg.store.RunInput`, track and hotspot inputs, and the
    evaluations. The run key depends on the files' hashes, the parameters, the solver version
    and the campaign date (:func:`trackdeg.pipeline.campaign.campaign_date` of ``measured_on``).
    Each hotspot section carries its end chainage, its length
    (:func:`trackdeg.network.physical.hotspot_length_m` at the track's design sleeper spacing)
    and, where the profile gives them, the coordinates of its sleepers. With ``spill_dir`` the
    track and hotspot inputs go into spills there (:mod:`trackdeg.pipeline.spill`); a sequence
    of evaluations (a list or a spill) is passed on as it is."""
    from trackdeg.network.physical import hotspot_length_m
    from trackdeg.pipeline.campaign import campaign_date
    from trackdeg.pipeline.spill import new_sequence
    from trackdeg.store import HotspotInput, RunInput, TrackSummaryInput

    detection: dict[str, Any] = {k: mapped.parameters[k] for k in ("threshold", "half_window", "merge_gap", "mode")
                                 if k in mapped.parameters}
    run = RunInput(input_hashes=mapped.input_hashes, parameters=mapped.parameters,
                   solver_version=SOLVER_VERSION, started_at=started_at,
                   finished_at=datetime.now(UTC), timings=timings or {}, label=label,
                   measured_on=campaign_date(mapped, measured_on), input_files=mapped.input_files,
                   detection=detection)
    where = mapped.extras.coordinates if mapped.extras is not None else {}
    tracks = new_sequence(spill_dir, "tracks")
    for summary in mapped.network.summaries:
        d = summary.to_dict()
        prof = mapped.profiles.get((summary.line_id, summary.track))
        lonlat = where.get((summary.line_id, summary.track))
        points = lonlat.at(np.asarray(prof.sleeper, dtype=np.int64)) if lonlat is not None and prof else None
        tracks.append(TrackSummaryInput(
            line_id=d["line_id"], track=d["track"], length_m=d["length_m"], n_sleepers=d["n_sleepers"],
            stiffness_mean_MN_per_m=d["stiffness_mean_MN_per_m"], stiffness_cov=d["stiffness_cov"],
            share_degraded=d["share_degraded"],
            profile_chainage_m=prof.chainage_m if prof else (),
            profile_stiffness_MN_per_m=prof.stiffness_MN_per_m if prof else (),
            profile_coordinates=points or ()))
    hotspots = new_sequence(spill_dir, "hotspots")
    for s in mapped.sections:
        h = s.hotspot
        lonlat = where.get((h.line_id, h.track))
        hotspots.append(HotspotInput(
            key=s.key, line_id=h.line_id, track=h.track, first_sleeper=h.first_sleeper,
            last_sleeper=h.last_sleeper, chainage_m=h.chainage, n1=s.n1, n2=h.n_degraded, n3=s.n3,
            r_values=h.r, baseline_stiffness_MN_per_m=h.baseline / N_PER_M_PER_MN_PER_M,  # N/m -> MN/m
            direction=s.direction,  # type: ignore[arg-type]
            chainage_end_m=h.chainage_end,
            length_m=hotspot_length_m(h.chainage, h.chainage_end, s.track.sleeper_spacing),
            coordinates=(lonlat.of(h.first_sleeper, h.last_sleeper) if lonlat is not None else None) or ()))
    return StoreInputs(run, tracks, hotspots, evaluations if isinstance(evaluations, Sequence) else list(evaluations))


def rank_run(inputs: StoreInputs) -> list[HotspotScore]:
    """The run's one ranking: :func:`trackdeg.store.write.rank` of its hotspots and
    evaluations (yearly MDD score, :mod:`trackdeg.network.ranking`), best first. Computed once
    per run and handed to the store, the result tables and the recordings."""
    from trackdeg.store.write import rank

    return rank(inputs.hotspots, inputs.evaluations)


def write_store(url: str | None, inputs: StoreInputs, ranking: Sequence[HotspotScore]) -> RunOutcome:
    """Write one run with its ranking (atomic, idempotent by run key); returns
    :class:`~trackdeg.store.RunOutcome`."""
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store import write_run

    return write_run(resolve_db_url(url), inputs.run, inputs.tracks, inputs.hotspots, inputs.evaluations,
                     ranking=ranking)


def top_hotspots(inputs: StoreInputs, ranking: Sequence[HotspotScore], top: int = TOP_N) -> list[dict[str, Any]]:
    """The ``top`` first (physical) hotspots of ``ranking`` (:func:`rank_run`) as result rows;
    ``direction`` is the worst direction's, ``direction_count`` how many were evaluated."""
    first = list(ranking)[:top]
    wanted = {s.hotspot for s in first}
    by_key = {h.key: h for h in inputs.hotspots if h.key in wanted}  # only those: the inputs may be spilled
    rows = []
    for s in first:
        h = by_key[s.hotspot]
        rows.append({"rank": s.rank, "hotspot": s.hotspot, "line_id": s.line_id, "track": s.track,
                     "direction": h.direction, "chainage_m": h.chainage_m, "first_sleeper": h.first_sleeper,
                     "last_sleeper": h.last_sleeper, "n_degraded": h.n2, "min_r": h.min_r,
                     "worst_traffic": s.worst_traffic, "worst_mdd_J": s.worst_mdd_J,
                     "score_J_per_year": s.score_J_per_year, "direction_count": s.direction_count,
                     "chainage_end_m": h.chainage_end_m, "length_m": h.length_m})
    return rows


def line_summary(inputs: StoreInputs, ranking: Sequence[HotspotScore]) -> list[dict[str, Any]]:
    """Per line: number of tracks, length [km], hotspot sections and summed score [J/yr] of
    ``ranking`` (:func:`rank_run`)."""
    lines: dict[str, dict[str, Any]] = {}
    for t in inputs.tracks:
        row = lines.setdefault(t.line_id, {"line_id": t.line_id, "tracks": 0, "length_km": 0.0,
                                           "hotspots": 0, "score_J_per_year": 0.0})
        row["tracks"] += 1
        row["length_km"] += t.length_m / M_PER_KM  # m -> km
    for s in ranking:
        lines[s.line_id]["hotspots"] += 1
        lines[s.line_id]["score_J_per_year"] += s.score_J_per_year
    return sorted(lines.values(), key=lambda r: r["line_id"])


# --------------------------------------------------------------------------------------
# Step 4: recordings
# --------------------------------------------------------------------------------------
def store_hotspot_ids(url: str | None, run_id: int) -> dict[str, int]:
    """Hotspot key -> the store's hotspot id, for run ``run_id`` (names the recordings' channels)."""
    from trackdeg.io.settings import resolve_db_url
    from trackdeg.store.read import section_ids

    return section_ids(resolve_db_url(url), run_id)  # every section: the ranking holds one per physical hotspot


def build_recordings(mapped: MappedNetwork, evaluations: Sequence[Evaluation], inputs: StoreInputs,
                     ranking: Sequence[HotspotScore], run_id: int, run_key: str, staging_dir: str | Path,
                     hotspot_ids: dict[str, int]) -> RecordingPaths:
    """Write ``run-<id>-<key8>.mcap`` and ``.rrd`` (:mod:`trackdeg.io.recordings`,
    :func:`trackdeg.io.recordings.recording_paths` of ``run_id`` and ``run_key``) into
    ``staging_dir`` (a staging folder inside the output folder; :func:`publish_recordings`
    moves them into the output folder). ``hotspot_ids``: key -> store id (:func:`store_hotspot_ids`), so the channels
    ``/hotspot/<id>/...`` carry the store's ids; ``ranking``: the run's (:func:`rank_run`).

    Both files are written in this process, streaming: the writers take the evaluations and the
    track profiles one at a time from their sequences (a spilled run's stay on disk,
    :mod:`trackdeg.pipeline.spill`), so the step's memory does not grow with the network.
    (Before 0.4 the MCAP file was written on a Dask worker from the whole run's records sent
    there: the records of a national network do not fit one message, and a spill is local.)
    """
    from trackdeg.io import recordings as rec

    summary, tracks, records = run_records(mapped, evaluations, inputs, ranking, run_id=run_id, run_key=run_key,
                                           hotspot_ids=hotspot_ids)
    mcap, rrd = rec.recording_paths(staging_dir, run_id, run_key)
    rec.write_mcap(mcap, summary, tracks, records, hotspot_ids)
    rrd_files = rec.write_rrd_parts(rrd, summary, tracks, records, hotspot_ids)
    return RecordingPaths(mcap, rrd_files[0], tuple(rrd_files[1:]))


def staging_dir_for(out_dir: str | Path, run_key: str) -> Path:
    """A new, empty staging folder *inside* ``out_dir`` (created if needed; same file system,
    so publishing is a rename), after removing the staging folders of dead runs there
    (:func:`trackdeg.pipeline.outdir.make_staging_dir`)."""
    return outdir.make_staging_dir(out_dir, run_key)


def publish_recordings(paths: RecordingPaths, out_dir: str | Path) -> RecordingPaths:
    """Move the staged recordings into ``out_dir`` (:func:`trackdeg.pipeline.outdir.publish`:
    flushed, then renamed within ``out_dir``'s file system): the Rerun recording's part files
    first, then the part files of an earlier recording of the same name that this one does
    not have are removed, then the MCAP file and the Rerun recording's first file (last); the
    staging folder is removed."""
    from trackdeg.io.recordings import rrd_parts_of

    parts = tuple(outdir.publish(list(paths.rrd_parts), out_dir)) if paths.rrd_parts else ()
    # before the first file appears: a reader that finds it finds exactly its parts
    for stale in set(rrd_parts_of(Path(out_dir).absolute() / paths.rrd.name)) - set(parts):
        stale.unlink(missing_ok=True)
    mcap, rrd = outdir.publish([paths.mcap, paths.rrd], out_dir)
    shutil.rmtree(paths.mcap.parent, ignore_errors=True)
    return RecordingPaths(mcap, rrd, parts)


def record_run(mapped: MappedNetwork, evaluations: Sequence[Evaluation], inputs: StoreInputs,
               ranking: Sequence[HotspotScore], outcome: RunOutcome, out_dir: str | Path,
               db_url: str | None) -> RecordingPaths:
    """Step 4: the stored run's recordings, staged in a hidden folder inside ``out_dir``
    (:func:`staging_dir_for`, :func:`build_recordings`) and renamed into it when both are
    complete (:func:`publish_recordings`); the staging folder is removed whatever happens
    (and, after a SIGKILL, by the next run into ``out_dir``)."""
    staging = staging_dir_for(out_dir, outcome.run_key)
    try:
        ids = store_hotspot_ids(db_url, outcome.run_id)
        staged = build_recordings(mapped, evaluations, inputs, ranking, outcome.run_id, outcome.run_key, staging,
                                  ids)
        return publish_recordings(staged, staging.parent)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
