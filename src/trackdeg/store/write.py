"""Writing a run: one transaction, idempotent by run key.

:func:`write_run` validates the inputs, ranks the hotspots (:func:`trackdeg.network.ranking.rank_hotspots`),
migrates the database if needed, and then writes the run, its tracks, hotspots, evaluations,
profiles and ranking in ONE transaction:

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
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from datetime import UTC, datetime
from typing import Any

import numpy as np
from sqlalchemy import insert, select, update
from sqlalchemy.engine import URL, Connection
from sqlalchemy.exc import IntegrityError

from trackdeg.network.ranking import HotspotScore, TrafficLoad, rank_hotspots
from trackdeg.store.engine import create_store_engine, open_connection
from trackdeg.store.errors import StoreInputError
from trackdeg.store.inputs import (
    EvaluationInput,
    Floats,
    HotspotInput,
    RunInput,
    RunOutcome,
    TrackSummaryInput,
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

#: Longest stiffness profile stored per track [points]; longer ones are decimated.
MAX_PROFILE_POINTS = 5000


def decimate_profile(
    chainage_m: Floats, stiffness: Floats, max_points: int = MAX_PROFILE_POINTS
) -> tuple[int, list[float], list[float]]:
    """``(step, chainage, stiffness)``: the profile itself if it has at most ``max_points``
    points, else one point per block of ``step`` consecutive sleepers, the block's softest
    sleeper (minimum stiffness, at its own chainage), so soft spots survive decimation."""
    x = np.asarray(chainage_m, dtype=float)
    k = np.asarray(stiffness, dtype=float)
    step = max(1, -(-k.size // max_points))  # ceil(n / max_points)
    if step == 1:
        return 1, x.tolist(), k.tolist()
    # blocks of `step` sleepers (the last one padded with +inf), the softest of each
    blocks = np.pad(k, (0, -k.size % step), constant_values=np.inf).reshape(-1, step)
    softest = np.argmin(blocks, axis=1) + step * np.arange(blocks.shape[0])
    return step, x[softest].tolist(), k[softest].tolist()


def _check_references(
    tracks: Sequence[TrackSummaryInput],
    hotspots: Sequence[HotspotInput],
    evaluations: Sequence[EvaluationInput],
) -> None:
    """:class:`StoreInputError` for duplicates, dangling references and unevaluated hotspots."""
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
    known_hotspots = set(hotspot_keys)
    seen: set[tuple[str, str]] = set()
    for e in evaluations:
        if e.hotspot not in known_hotspots:
            raise StoreInputError(f"evaluation {e.traffic!r} of unknown hotspot {e.hotspot!r}")
        if (e.hotspot, e.traffic) in seen:
            raise StoreInputError(f"hotspot {e.hotspot!r} evaluated twice for traffic {e.traffic!r}")
        seen.add((e.hotspot, e.traffic))
    evaluated = {h for h, _ in seen}
    missing = sorted(known_hotspots - evaluated)
    if missing:
        raise StoreInputError(f"hotspots without any evaluation: {missing[:10]}")


def rank(hotspots: Sequence[HotspotInput], evaluations: Sequence[EvaluationInput]) -> list[HotspotScore]:
    """The ranking of the run's hotspots (:func:`trackdeg.network.ranking.rank_hotspots`)."""
    where = {h.key: (h.line_id, h.track) for h in hotspots}
    return rank_hotspots(
        TrafficLoad(
            hotspot=e.hotspot,
            line_id=where[e.hotspot][0],
            track=where[e.hotspot][1],
            traffic=e.traffic,
            mdd_J=e.mdd_J,
            rms_dd_J=e.rms_dd_J,
            axles_per_day=e.axles_per_day,
        )
        for e in evaluations
    )


def _existing_run(connection: Connection, run_key: str) -> int | None:
    return connection.execute(select(Run.id).where(Run.run_key == run_key)).scalar_one_or_none()


def write_run(
    url: str | URL | None,
    run: RunInput,
    tracks: Sequence[TrackSummaryInput],
    hotspots: Sequence[HotspotInput],
    evaluations: Sequence[EvaluationInput],
) -> RunOutcome:
    """Write one complete run to the store at ``url`` (see the module docstring for the
    atomicity, idempotency and concurrency rules); migrates the schema first if needed.

    Raises :class:`StoreInputError` for inconsistent inputs (before touching the database),
    :class:`StoreURLError` / :class:`StoreConnectionError` for a bad or unreachable database.
    """
    _check_references(tracks, hotspots, evaluations)
    scores = rank(hotspots, evaluations)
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
    evaluations: Sequence[EvaluationInput],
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
            "n_hotspots": len(hotspots),
            "n_evaluations": len(evaluations),
        },
    ).scalar_one()
    track_ids = _insert_tracks(connection, run_id, tracks, hotspots)
    hotspot_ids = _insert_hotspots(connection, run_id, track_ids, hotspots)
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
    counts: dict[tuple[str, str], int] = {}
    for h in hotspots:
        counts[(h.line_id, h.track)] = counts.get((h.line_id, h.track), 0) + 1
    rows = []
    for t in tracks:
        step, chainage, stiffness = decimate_profile(t.profile_chainage_m, t.profile_stiffness_MN_per_m)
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
            }
        )
    ids = _insert_returning_ids(connection, TrackRow, rows)
    return {(t.line_id, t.track): i for t, i in zip(tracks, ids, strict=True)}


def _insert_hotspots(
    connection: Connection,
    run_id: int,
    track_ids: dict[tuple[str, str], int],
    hotspots: Sequence[HotspotInput],
) -> dict[str, int]:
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
        }
        for h in hotspots
    ]
    ids = _insert_returning_ids(connection, HotspotRow, rows)
    return {h.key: i for h, i in zip(hotspots, ids, strict=True)}


def _insert_evaluations(
    connection: Connection,
    run_id: int,
    hotspot_ids: dict[str, int],
    evaluations: Sequence[EvaluationInput],
) -> None:
    rows = [
        {
            "run_id": run_id,
            "hotspot_id": hotspot_ids[e.hotspot],
            "traffic": e.traffic,
            "speed_kmh": e.speed_kmh,
            "unsprung_mass_kg": e.unsprung_mass_kg,
            "wheel_load_kN": e.wheel_load_kN,
            "axles_per_day": e.axles_per_day,
            "rms_J": e.rms_J,
            "mdd_J": e.mdd_J,
            "mdd_index": e.mdd_index,
            "mdd_sleeper": e.mdd_sleeper,
            "mdd_chainage_m": e.mdd_chainage_m,
            "rms_dd_J": e.rms_dd_J,
            "dd_degraded_J": e.dd_degraded_J,
            "uniform_energy_J": e.uniform_energy_J,
            "converged": e.converged,
            "achieved_tolerance": e.achieved_tolerance,
        }
        for e in evaluations
    ]
    ids = _insert_returning_ids(connection, EvaluationRow, rows)
    profiles = [
        {
            "evaluation_id": i,
            "sleeper": list(e.sleepers),
            "chainage_m": list(e.chainage_m),
            "energy_J": list(e.energy_J),
            "dd_J": list(e.dd_J),
        }
        for e, i in zip(evaluations, ids, strict=True)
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
        }
        for s in scores
    ]
    if rows:
        connection.execute(insert(RankingRow), rows)
