"""Writing a run: one transaction, idempotent by run key.

:func:`write_run` validates the inputs, takes the run's ranking (given, or computed once with
:func:`rank`), migrates the database if needed, and then writes the run, its tracks, hotspots,
evaluations (:class:`trackdeg.network.evaluation.Evaluation`), profiles and ranking in ONE
transaction:

- **Atomic.** The run row is inserted with status ``writing`` and set to ``complete`` as the
  last statement of the same transaction; other connections see nothing until the commit, and
  any error rolls the whole transaction back, leaving the store as it was.
- **Idempotent.** The run key is a hash of the inputs' content hashes, the parameters and the
  solver version (:func:`trackdeg.store.inputs.compute_run_key`). If a run with that key exists,
  :func:`write_run` returns it with ``created=False`` and writes nothing: the first complete
  write of a key wins and is never replaced or duplicated. A different key (new inputs, new
  parameters or a new solver version) is a new run.
- **Concurrent.** Different runs written at the same time both succeed (PostgreSQL: row-level
  locking; SQLite: writers queue on the file lock, ``BEGIN IMMEDIATE``). Two writers of the
  same key: the unique constraint on ``runs.run_key`` lets one win; the other gets the winner's
  run with ``created=False``.

**One ranking per run.** :func:`rank` is the one adapter from the store's inputs to
:func:`trackdeg.network.ranking.rank_hotspots`. The pipeline calls it once per run and passes the
result to :func:`write_run` (``ranking=``), to its console summary and to the recordings, so all
of them show the same ranking computed once; :func:`write_run` computes it only when not given.

Stored profiles: ``sleeper``, ``chainage_m`` and ``energy_J`` have one value per support of the
period (N); ``dd_J`` is DD_i = E_{i+1} - E_i (Eq. (45) in [1]), N - 1 values.

[1] M. Sadri, T. Lu, M. Steenbergen (2019), J. Sound Vib. 455, 203-220.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import insert, select, update
from sqlalchemy.engine import URL, Connection
from sqlalchemy.exc import IntegrityError

from trackdeg._iterables import batched
from trackdeg.errors import StoreInputError
from trackdeg.io.recordings.records import MAX_PROFILE_POINTS, decimate_indices
from trackdeg.network.ranking import HotspotScore, rank_hotspots
from trackdeg.store.engine import create_store_engine, open_connection
from trackdeg.store.inputs import (
    Floats,
    HotspotInput,
    RunInput,
    RunOutcome,
    TrackSummaryInput,
    validate_evaluation,
)
from trackdeg.store.migrate import migrate_connection
from trackdeg.store.models import (
    STATUS_COMPLETE,
    STATUS_WRITING,
    EvaluationProfileRow,
    EvaluationRow,
    HotspotRow,
    RankingRow,
    Run,
    TrackRow,
)
from trackdeg.store.physical import hotspot_length_m, physical_loads, rounded_speed_kmh, section_end_chainage

if TYPE_CHECKING:
    from trackdeg.network.evaluation import Evaluation


def decimate_profile(
    chainage_m: Floats, stiffness: Floats, max_points: int = MAX_PROFILE_POINTS
) -> tuple[int, list[float], list[float]]:
    """The stored stiffness profile of a track.

    Parameters
    ----------
    chainage_m : sequence of float
        (n,) chainage of each sleeper [m].
    stiffness : sequence of float
        (n,) support stiffness of each sleeper [MN/m].
    max_points : int
        Most points stored [-].

    Returns
    -------
    step, chainage, stiffness : int, list of float, list of float
        The profile itself (``step`` 1) if it has at most ``max_points`` points, else one
        point per block of ``step`` consecutive sleepers, the block's softest sleeper at its
        own chainage (:func:`trackdeg.io.recordings.records.decimate_indices`), so soft spots
        survive decimation.
    """
    x = np.asarray(chainage_m, dtype=float)
    step, kept = decimate_indices(np.asarray(stiffness, dtype=float), max_points)
    return step, x[kept].tolist(), np.asarray(stiffness, dtype=float)[kept].tolist()


def _check_references(
    tracks: Sequence[TrackSummaryInput],
    hotspots: Sequence[HotspotInput],
    evaluations: Sequence[Evaluation],
) -> None:
    """:class:`StoreInputError` for duplicates, dangling references, unevaluated hotspots and
    evaluations that do not pass :func:`~trackdeg.store.inputs.validate_evaluation` or lie
    elsewhere than their hotspot (line, track, direction)."""
    track_keys = [(t.line_id, t.track) for t in tracks]
    track_twice = sorted(k for k, n in Counter(track_keys).items() if n > 1)
    if track_twice:
        raise StoreInputError(f"track given twice: {track_twice[:10]}")
    hotspot_keys = [h.key for h in hotspots]
    key_twice = sorted(k for k, n in Counter(hotspot_keys).items() if n > 1)
    if key_twice:
        raise StoreInputError(f"hotspot key given twice: {key_twice[:10]}")
    known_tracks = set(track_keys)
    for h in hotspots:
        if (h.line_id, h.track) not in known_tracks:
            raise StoreInputError(
                f"hotspot {h.key!r} lies on track {h.line_id}/{h.track}, which has no "
                f"TrackSummaryInput; tracks given: {sorted(known_tracks)}"
            )
    # where each hotspot lies (not the inputs themselves: they may be spilled, one at a time)
    known_hotspots = {h.key: (h.line_id, h.track, h.direction) for h in hotspots}
    seen: set[tuple[str, str | None]] = set()
    for e in evaluations:
        where = known_hotspots.get(e.section_key)
        if where is None:
            raise StoreInputError(f"evaluation {e.traffic!r} of unknown hotspot {e.section_key!r}")
        validate_evaluation(e)
        if (e.line_id, e.track, e.direction) != where:
            raise StoreInputError(
                f"evaluation {e.section_key!r}/{e.traffic!r} lies on {e.line_id}/{e.track} ({e.direction}), "
                f"its hotspot on {where[0]}/{where[1]} ({where[2]})"
            )
        if (e.section_key, e.traffic) in seen:
            raise StoreInputError(f"hotspot {e.section_key!r} evaluated twice for traffic {e.traffic!r}")
        seen.add((e.section_key, e.traffic))
    evaluated = {h for h, _ in seen}
    missing = sorted(set(known_hotspots) - evaluated)
    if missing:
        raise StoreInputError(f"hotspots without any evaluation: {missing[:10]}")


def rank(hotspots: Sequence[HotspotInput], evaluations: Sequence[Evaluation]) -> list[HotspotScore]:
    """The ranking of a run's physical hotspots: the one adapter from the store's inputs to
    :func:`trackdeg.network.ranking.rank_hotspots`. The sections of one stretch of track
    (line, track, first..last sleeper; one per direction) form one physical hotspot
    (:func:`trackdeg.network.physical.physical_key`), scored over all its directions and classes.

    Parameters
    ----------
    hotspots : sequence of HotspotInput
        The run's hotspot sections (their line, track, sleepers and direction place the
        evaluations).
    evaluations : sequence of Evaluation
        Every evaluation of those hotspots (``section_key`` = :attr:`HotspotInput.key`); its
        ``mdd_J``, ``rms_dd_J`` [J per axle passage] and ``axles_per_day`` [1/d] are used.

    Returns
    -------
    list of HotspotScore
        One score per evaluated physical hotspot, by rank (score = sum over directions and
        classes of MDD x axles per day x 365 [J/yr]; see :mod:`trackdeg.network.ranking`).

    Raises
    ------
    trackdeg.errors.StoreInputError
        If an evaluation names an unknown hotspot.
    """
    sections = [{"key": h.key, "line_id": h.line_id, "track": h.track, "first_sleeper": h.first_sleeper,
                 "last_sleeper": h.last_sleeper, "direction": h.direction} for h in hotspots]
    missing = sorted({e.section_key for e in evaluations} - {h.key for h in hotspots})
    if missing:
        raise StoreInputError(f"evaluations of unknown hotspots: {missing[:10]}")
    loads = physical_loads(sections, (
        {"section_key": e.section_key, "traffic": e.traffic, "mdd_J": e.mdd_J, "rms_dd_J": e.rms_dd_J,
         "axles_per_day": e.axles_per_day} for e in evaluations))
    return rank_hotspots(loads)


def _check_ranking(hotspots: Sequence[HotspotInput], ranking: Sequence[HotspotScore]) -> None:
    """:class:`StoreInputError` unless ``ranking`` ranks every hotspot section once (in one
    physical hotspot, with the ranking's section one of them), 1..n."""
    keys = sorted(h.key for h in hotspots)
    named = sorted(k for s in ranking for k in (s.sections or (s.hotspot,)))
    if named != keys or any(s.sections and s.hotspot not in s.sections for s in ranking):
        raise StoreInputError(
            f"the ranking names {len(named)} hotspot sections, not the run's {len(keys)} (each once); "
            "pass the ranking of these inputs (trackdeg.store.write.rank) or none"
        )
    if sorted(s.rank for s in ranking) != list(range(1, len(ranking) + 1)):
        raise StoreInputError("the ranking's ranks are not 1..n")


def _existing_run(connection: Connection, run_key: str) -> int | None:
    return connection.execute(select(Run.id).where(Run.run_key == run_key)).scalar_one_or_none()


def write_run(
    url: str | URL | None,
    run: RunInput,
    tracks: Sequence[TrackSummaryInput],
    hotspots: Sequence[HotspotInput],
    evaluations: Sequence[Evaluation],
    *,
    ranking: Sequence[HotspotScore] | None = None,
) -> RunOutcome:
    """Write one complete run to the store at ``url`` (see the module docstring for the
    atomicity, idempotency and concurrency rules); migrates the schema first if needed.

    Parameters
    ----------
    url : str or URL or None
        The store (``None``: the configured one, :func:`trackdeg.io.settings.resolve_db_url`).
    run, tracks, hotspots
        The run's identity, tracks and hotspots (:mod:`trackdeg.store.inputs`).
    evaluations : sequence of Evaluation
        Every evaluation of the hotspots, one per hotspot and traffic class.
    ranking : sequence of HotspotScore, optional
        The run's ranking, :func:`rank` ``(hotspots, evaluations)``. The pipeline computes it
        once per run and passes it here (and to its summary and recordings); ``None`` computes
        it here.

    Raises :class:`StoreInputError` for inconsistent inputs (before touching the database),
    :class:`StoreURLError` / :class:`StoreConnectionError` for a bad or unreachable database.
    """
    _check_references(tracks, hotspots, evaluations)
    if ranking is None:
        scores = rank(hotspots, evaluations)
    else:
        scores = list(ranking)
        _check_ranking(hotspots, scores)
    run_key = run.run_key
    with open_connection(create_store_engine(url, write=True)) as connection:
        migrate_connection(connection)
        try:
            with connection.begin():
                existing = _existing_run(connection, run_key)
                if existing is not None:
                    return RunOutcome(run_id=existing, run_key=run_key, created=False)
                run_id = _write_all(connection, run, run_key, tracks, hotspots, evaluations, scores)
        except IntegrityError:
            # Another writer committed the same run key first: theirs is the run.
            winner = _existing_run(connection, run_key)
            connection.rollback()
            if winner is None:
                raise
            return RunOutcome(run_id=winner, run_key=run_key, created=False)
    return RunOutcome(run_id=run_id, run_key=run_key, created=True)


def _write_all(
    connection: Connection,
    run: RunInput,
    run_key: str,
    tracks: Sequence[TrackSummaryInput],
    hotspots: Sequence[HotspotInput],
    evaluations: Sequence[Evaluation],
    scores: Sequence[HotspotScore],
) -> int:
    """Every insert of one run, inside the caller's transaction; returns the run id."""
    t0 = time.perf_counter()
    run_id = connection.execute(
        insert(Run).returning(Run.id),
        {
            "run_key": run_key,
            "status": STATUS_WRITING,
            "solver_version": run.solver_version,
            "label": run.label,
            "parameters": dict(run.parameters),
            "input_hashes": dict(run.input_hashes),
            "timings": dict(run.timings),
            "started_at": run.started_at,
            "finished_at": run.finished_at,
            "n_tracks": len(tracks),
            "n_hotspots": len(scores),  # physical hotspots
            "n_evaluations": len(evaluations),
            "measured_on": run.measured_on,
            "input_files": {name: {"name": run.input_files.get(name), "sha256": digest}
                            for name, digest in run.input_hashes.items()},
            "detection": dict(run.detection) or None,
        },
    ).scalar_one()
    track_ids = _insert_tracks(connection, run_id, tracks, hotspots)
    hotspot_ids = _insert_hotspots(connection, run_id, track_ids, hotspots, evaluations)
    _insert_evaluations(connection, run_id, hotspot_ids, evaluations)
    _insert_rankings(connection, run_id, hotspot_ids, scores)
    connection.execute(
        update(Run)
        .where(Run.id == run_id)
        .values(
            status=STATUS_COMPLETE,
            written_at=datetime.now(UTC),
            write_s=time.perf_counter() - t0,
        )
    )
    return run_id


#: Rows per INSERT statement of one table: the inputs are turned into rows one batch at a time,
#: so the store write holds one batch, not the run (a national network has ~10^5 evaluations
#: with ~40 per-sleeper values each) [-].
INSERT_BATCH_ROWS = 2000


def _insert_returning_ids(connection: Connection, model: Any, rows: list[dict[str, Any]]) -> list[int]:
    """Insert ``rows`` (one executemany with RETURNING) and return their ids in row order."""
    if not rows:
        return []
    result = connection.execute(insert(model).returning(model.id, sort_by_parameter_order=True), rows)
    return list(result.scalars())


def _insert_tracks(
    connection: Connection,
    run_id: int,
    tracks: Sequence[TrackSummaryInput],
    hotspots: Sequence[HotspotInput],
) -> dict[tuple[str, str], int]:
    places = {(h.line_id, h.track, h.first_sleeper, h.last_sleeper) for h in hotspots}
    counts = Counter((line_id, track) for line_id, track, _, _ in places)  # physical hotspots
    out: dict[tuple[str, str], int] = {}
    for batch in batched(tracks, TRACK_BATCH_ROWS):
        rows = []
        for t in batch:
            step, chainage, stiffness = decimate_profile(t.profile_chainage_m, t.profile_stiffness_MN_per_m)
            coordinates = None
            if t.profile_coordinates:
                _, kept = decimate_indices(np.asarray(t.profile_stiffness_MN_per_m, dtype=float), MAX_PROFILE_POINTS)
                coordinates = [list(t.profile_coordinates[int(i)]) for i in kept]
            rows.append(
                {
                    "run_id": run_id,
                    "line_id": t.line_id,
                    "track": t.track,
                    "length_m": t.length_m,
                    "n_sleepers": t.n_sleepers,
                    "stiffness_mean_MN_per_m": t.stiffness_mean_MN_per_m,
                    "stiffness_cov": t.stiffness_cov,
                    "share_degraded": t.share_degraded,
                    "n_hotspots": counts.get((t.line_id, t.track), 0),
                    "profile_step": step,
                    "profile_chainage_m": chainage,
                    "profile_stiffness_MN_per_m": stiffness,
                    "profile_coordinates": coordinates,
                }
            )
        ids = _insert_returning_ids(connection, TrackRow, rows)
        out.update({(t.line_id, t.track): i for t, i in zip(batch, ids, strict=True)})
    return out


#: Tracks per INSERT (each row holds a profile of up to MAX_PROFILE_POINTS values) [-].
TRACK_BATCH_ROWS = 50


def _insert_hotspots(
    connection: Connection,
    run_id: int,
    track_ids: dict[tuple[str, str], int],
    hotspots: Sequence[HotspotInput],
    evaluations: Sequence[Evaluation],
) -> dict[str, int]:
    ends = _section_ends(hotspots, evaluations)
    out: dict[str, int] = {}
    for batch in batched(hotspots, INSERT_BATCH_ROWS):
        rows = [
            {
                "run_id": run_id,
                "track_id": track_ids[(h.line_id, h.track)],
                "hotspot_key": h.key,
                "first_sleeper": h.first_sleeper,
                "last_sleeper": h.last_sleeper,
                "chainage_m": h.chainage_m,
                "n1": h.n1,
                "n2": h.n2,
                "n3": h.n3,
                "r_values": list(h.r_values),
                "min_r": h.min_r,
                "baseline_stiffness_MN_per_m": h.baseline_stiffness_MN_per_m,
                "direction": h.direction,
                "chainage_end_m": ends[h.key][0],
                "length_m": ends[h.key][1],
                "coordinates": [list(p) for p in h.coordinates] or None,
            }
            for h in batch
        ]
        ids = _insert_returning_ids(connection, HotspotRow, rows)
        out.update({h.key: i for h, i in zip(batch, ids, strict=True)})
    return out


def _section_ends(hotspots: Sequence[HotspotInput],
                  evaluations: Sequence[Evaluation]) -> dict[str, tuple[float | None, float | None]]:
    """Per section key ``(chainage_end_m, length_m)``: as given, else from the first evaluation
    of the physical hotspot's ``down`` section (exact), else of its own
    (:func:`trackdeg.store.physical.section_end_chainage`); ``(None, None)`` without either."""
    # per section key what its end needs (the inputs themselves may be spilled)
    shape = {h.key: (h.direction, h.n1, h.n2, (h.line_id, h.track, h.first_sleeper, h.last_sleeper))
             for h in hotspots}
    derived: dict[tuple[str, str, int, int], tuple[int, float, float]] = {}
    done: set[str] = set()
    for e in evaluations:  # the first evaluation of each section
        if e.section_key in done or e.section_key not in shape:
            continue
        done.add(e.section_key)
        chainage: Any = e.chainage_m
        if chainage is None or len(chainage) == 0:
            continue
        direction, n1, n2, place = shape[e.section_key]
        last, spacing = section_end_chainage(direction, n1, n2, chainage)
        exact = 0 if direction == "down" else 1
        if place not in derived or exact < derived[place][0]:
            derived[place] = (exact, last, spacing)
    out: dict[str, tuple[float | None, float | None]] = {}
    for h in hotspots:
        found = derived.get((h.line_id, h.track, h.first_sleeper, h.last_sleeper))
        end: float | None = h.chainage_end_m if h.chainage_end_m is not None else (found[1] if found else None)
        length: float | None = h.length_m
        if length is None and end is not None and found is not None:
            length = hotspot_length_m(h.chainage_m, end, found[2])
        out[h.key] = (None if end is None else float(end), None if length is None else float(length))
    return out


#: The float columns of ``evaluations`` taken as they are from :class:`Evaluation`.
_FLOAT_COLUMNS = ("speed_kmh", "unsprung_mass_kg", "wheel_load_kN", "axles_per_day", "rms_J", "mdd_J", "rms_dd_J",
                  "dd_degraded_J", "uniform_energy_J")  # fmt: skip


def _insert_evaluations(
    connection: Connection,
    run_id: int,
    hotspot_ids: dict[str, int],
    evaluations: Sequence[Evaluation],
) -> None:
    for batch in batched(evaluations, INSERT_BATCH_ROWS):
        rows = [
            {
                "run_id": run_id,
                "hotspot_id": hotspot_ids[e.section_key],
                "traffic": e.traffic,
                **{name: float(getattr(e, name)) for name in _FLOAT_COLUMNS},
                "speed_kmh": rounded_speed_kmh(e.speed_kmh),
                "mdd_index": int(e.mdd_index),
                "mdd_sleeper": e.mdd_sleeper,
                "mdd_chainage_m": e.mdd_chainage_m,
                "converged": bool(e.converged),
                "achieved_tolerance": e.achieved_tolerance,
                "sleeper_harmonics": int(e.sleeper_harmonics),
                # the raw estimate; NaN has no portable SQL value (SQLite stores it as NULL)
                "error_estimate": None if math.isnan(e.error_estimate) else float(e.error_estimate),
            }
            for e in batch
        ]
        ids = _insert_returning_ids(connection, EvaluationRow, rows)
        profiles = [
            {
                "evaluation_id": i,
                "sleeper": e.sleepers.tolist(),
                "chainage_m": e.chainage_m.tolist(),
                "energy_J": e.energy_J.tolist(),
                "dd_J": e.dd_J.tolist(),  # DD_i = E_{i+1} - E_i (Eq. 45), N - 1 values
            }
            for e, i in zip(batch, ids, strict=True)
        ]
        if profiles:
            connection.execute(insert(EvaluationProfileRow), profiles)


def _insert_rankings(
    connection: Connection,
    run_id: int,
    hotspot_ids: dict[str, int],
    scores: Sequence[HotspotScore],
) -> None:
    rows = [
        {
            "run_id": run_id,
            "hotspot_id": hotspot_ids[s.hotspot],
            "rank": s.rank,
            "rank_in_line": s.rank_in_line,
            "rank_in_track": s.rank_in_track,
            "score_J_per_year": s.score_J_per_year,
            "score_rms_J_per_year": s.score_rms_J_per_year,
            "worst_traffic": s.worst_traffic,
            "mdd_J": s.worst_mdd_J,
            "direction_count": s.direction_count,
            "worst_direction": s.worst_direction,
        }
        for s in scores
    ]
    if rows:
        connection.execute(insert(RankingRow), rows)
