"""Campaigns in the store: the run before a run (per track), the comparison of two runs, the
``hotspot_history`` view and the work list (ranking + priority band + trend).

**Campaign order.** The runs that hold a track are ordered by measurement date
(``runs.measured_on``); runs without a date come first, in the order written (``written_at``,
then id). The same order drives the ``hotspot_history`` view (revision 0004), so the view and
these functions agree on which run is the previous campaign of a track.

The matching and the statuses are :mod:`trackdeg.network.campaigns` (pure): hotspots of the
same line and track match where their sleeper spans overlap.
"""

from __future__ import annotations

import json
from collections import defaultdict
from datetime import date
from typing import Any

import pandas as pd
from sqlalchemy import text
from sqlalchemy.engine import URL, Connection

from trackdeg.errors import RunNotFoundError
from trackdeg.network.campaigns import (
    DEFAULT_UNCHANGED_BAND,
    CampaignHotspot,
    Change,
    PriorityThresholds,
    compare_campaigns,
    trends,
)
from trackdeg.store.models import HOTSPOT_HISTORY_COLUMNS, HOTSPOT_HISTORY_VIEW, HOTSPOT_RANKING_VIEW
from trackdeg.store.read import RunRef, reading, resolve_run

#: Columns of the work list (:func:`worklist`), in order.
WORKLIST_COLUMNS = (
    "rank",
    "priority",
    "line_id",
    "track",
    "first_sleeper",
    "last_sleeper",
    "chainage_start_m",
    "chainage_end_m",
    "length_m",
    "n_degraded",
    "min_r",
    "worst_traffic",
    "worst_direction",
    "direction_count",
    "score_J_per_year",
    "trend",
    "previous_score_J_per_year",
    "previous_run_id",
    "run_id",
    "measured_on",
    "hotspot_id",
)

#: The JSON keys of ``trackdeg compare --json``, in order.
COMPARE_KEYS = ("line_id", "track", "first_sleeper", "last_sleeper", "status", "score_a_J_per_year",
                "score_b_J_per_year")


def _track_runs(connection: Connection) -> list[dict[str, Any]]:
    """Every (line, track) of every complete run, in campaign order."""
    rows = connection.execute(text(
        "SELECT t.line_id, t.track, r.id AS run_id, r.measured_on, r.written_at FROM tracks AS t "
        "JOIN runs AS r ON r.id = t.run_id WHERE r.status = 'complete'"
    )).all()
    out = [dict(r._mapping) for r in rows]
    out.sort(key=lambda r: (r["measured_on"] is not None, str(r["measured_on"] or ""), str(r["written_at"] or ""),
                            r["run_id"]))
    return out


def previous_runs(connection: Connection, run_id: int) -> dict[tuple[str, str], int]:
    """``(line_id, track) -> the id of the complete run before run_id`` (campaign order) that
    holds that track, for every track of ``run_id`` that has one."""
    by_track: dict[tuple[str, str], list[int]] = defaultdict(list)
    for r in _track_runs(connection):
        by_track[(r["line_id"], r["track"])].append(r["run_id"])
    out = {}
    for key, ids in by_track.items():
        if run_id in ids and ids.index(run_id) > 0:
            out[key] = ids[ids.index(run_id) - 1]
    return out


def _ranked(connection: Connection, run_id: int) -> pd.DataFrame:
    rows = connection.execute(text(f'SELECT * FROM {HOTSPOT_RANKING_VIEW} WHERE run_id = :r ORDER BY "rank"'),
                              {"r": run_id})
    return pd.DataFrame(rows.mappings().all())


def _by_track(found: list[CampaignHotspot]) -> dict[tuple[str, str], list[CampaignHotspot]]:
    out: dict[tuple[str, str], list[CampaignHotspot]] = defaultdict(list)
    for h in found:
        out[(h.line_id, h.track)].append(h)
    return out


def _campaign_hotspots(frame: pd.DataFrame) -> list[CampaignHotspot]:
    if frame.empty:
        return []
    return [CampaignHotspot(str(r.line_id), str(r.track), int(r.first_sleeper), int(r.last_sleeper),
                            float(r.score_J_per_year)) for r in frame.itertuples()]


def _measured_on(connection: Connection, run_id: int) -> date | None:
    value = connection.execute(text("SELECT measured_on FROM runs WHERE id = :r"), {"r": run_id}).scalar_one()
    return date.fromisoformat(value) if isinstance(value, str) else value


def compare_runs(url: str | URL | None, run_a: RunRef, run_b: RunRef,
                 band: float = DEFAULT_UNCHANGED_BAND) -> tuple[int, int, list[Change]]:
    """``(run id A, run id B, changes)``: the physical hotspots of two complete runs matched
    (:func:`trackdeg.network.campaigns.compare_campaigns`), A taken as the earlier. Only the
    tracks both runs hold are compared (a track measured in one run only has no change)."""
    with reading(url) as connection:
        ids = []
        for ref in (run_a, run_b):
            found = resolve_run(connection, ref)
            if found is None:
                raise RunNotFoundError("the store holds no complete run yet")
            ids.append(found)
        a, b = (_ranked(connection, i) for i in ids)
        tracks = [{(str(r[0]), str(r[1])) for r in connection.execute(
            text("SELECT line_id, track FROM tracks WHERE run_id = :r"), {"r": i})} for i in ids]
    common = tracks[0] & tracks[1]
    keep = [h for h in _campaign_hotspots(a) if (h.line_id, h.track) in common]
    keep_b = [h for h in _campaign_hotspots(b) if (h.line_id, h.track) in common]
    return ids[0], ids[1], compare_campaigns(keep, keep_b, band)


def change_records(changes: list[Change]) -> list[dict[str, Any]]:
    """The changes as the JSON records of ``trackdeg compare --json`` (:data:`COMPARE_KEYS`)."""
    return [{k: getattr(c, k) for k in COMPARE_KEYS} for c in changes]


def ranked_with_trend(connection: Connection, run_id: int,
                      band: float = DEFAULT_UNCHANGED_BAND) -> pd.DataFrame:
    """The ``hotspot_ranking`` rows of ``run_id`` plus ``trend`` (against the previous campaign
    of each hotspot's track; None where the track has none), ``previous_run_id`` and
    ``previous_score_J_per_year`` (summed over the matching hotspots of that run)."""
    frame = _ranked(connection, run_id)
    if frame.empty:
        return frame.assign(trend=[], previous_run_id=[], previous_score_J_per_year=[])
    before = previous_runs(connection, run_id)
    trend: list[str | None] = [None] * len(frame)
    previous_id: list[int | None] = [None] * len(frame)
    previous_score: list[float | None] = [None] * len(frame)
    current = _campaign_hotspots(frame)
    earlier = {prev: _by_track(_campaign_hotspots(_ranked(connection, prev))) for prev in set(before.values())}
    by_track: dict[tuple[str, str], list[int]] = defaultdict(list)
    for i, h in enumerate(current):
        by_track[(h.line_id, h.track)].append(i)
    for key, rows in by_track.items():
        if key not in before:
            continue
        prev = before[key]
        old = earlier[prev].get(key, [])
        mine = [current[i] for i in rows]
        changes = compare_campaigns(old, mine, band)
        status = trends(old, mine, band)
        scores = {}
        for c in changes:
            for first, last in c.members_b:
                scores[(first, last)] = c.score_a_J_per_year
        for i, s in zip(rows, status, strict=True):
            trend[i] = s
            previous_id[i] = prev
            previous_score[i] = scores.get((current[i].first_sleeper, current[i].last_sleeper))
    return frame.assign(trend=trend, previous_run_id=previous_id, previous_score_J_per_year=previous_score)


def hotspots_with_trend(url: str | URL | None, run: RunRef = None,
                        band: float = DEFAULT_UNCHANGED_BAND) -> pd.DataFrame:
    """:func:`ranked_with_trend` of ``run`` (default: the latest complete run); empty if none."""
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            return pd.DataFrame()
        return ranked_with_trend(connection, run_id, band)


def worklist(url: str | URL | None, run: RunRef = None, thresholds: PriorityThresholds | None = None,
             band: float = DEFAULT_UNCHANGED_BAND) -> pd.DataFrame:
    """The work list of ``run`` (default: the latest complete run): one row per physical
    hotspot in rank order, columns :data:`WORKLIST_COLUMNS` (``priority`` from ``thresholds``,
    ``trend`` against the previous campaign). :class:`RunNotFoundError` if the store holds no
    complete run."""
    limits = thresholds or PriorityThresholds()
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            raise RunNotFoundError("the store holds no complete run yet")
        frame = ranked_with_trend(connection, run_id, band)
        measured = _measured_on(connection, run_id)
    if frame.empty:
        return pd.DataFrame({c: [] for c in WORKLIST_COLUMNS})
    frame = frame.rename(columns={"chainage_m": "chainage_start_m"})
    frame["priority"] = [limits.band(float(v)) for v in frame["score_J_per_year"]]
    frame["measured_on"] = measured.isoformat() if measured is not None else None
    return frame[list(WORKLIST_COLUMNS)].reset_index(drop=True)


def history(url: str | URL | None, line: str | None = None) -> pd.DataFrame:
    """The ``hotspot_history`` view (columns :data:`HOTSPOT_HISTORY_COLUMNS`), ordered by line,
    track, first sleeper and campaign; ``line`` keeps one line."""
    names = ", ".join(f'"{c}"' for c in HOTSPOT_HISTORY_COLUMNS)
    sql = f"SELECT {names} FROM {HOTSPOT_HISTORY_VIEW}"
    params: dict[str, Any] = {}
    if line is not None:
        sql += " WHERE line_id = :line"
        params["line"] = line
    sql += " ORDER BY line_id, track, first_sleeper, last_sleeper, campaign"
    with reading(url) as connection:
        rows = connection.execute(text(sql), params).all()
    return pd.DataFrame([tuple(r) for r in rows], columns=list(HOTSPOT_HISTORY_COLUMNS))


def changes_since_previous(url: str | URL | None, run: RunRef = None,
                           band: float = DEFAULT_UNCHANGED_BAND) -> list[tuple[int, Change]]:
    """Per track of ``run`` (default: the latest complete run) that an earlier campaign holds,
    the changes from that campaign (``gone`` ones included): ``[(previous run id, change)]``,
    by line, track and sleeper."""
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            raise RunNotFoundError("the store holds no complete run yet")
        before = previous_runs(connection, run_id)
        current = _by_track(_campaign_hotspots(_ranked(connection, run_id)))
        earlier = {prev: _by_track(_campaign_hotspots(_ranked(connection, prev))) for prev in set(before.values())}
    out: list[tuple[int, Change]] = []
    for key, prev in sorted(before.items()):
        old = earlier[prev].get(key, [])
        mine = current.get(key, [])
        out.extend((prev, c) for c in compare_campaigns(old, mine, band))
    return out


def run_info(url: str | URL | None, run: RunRef = None) -> dict[str, Any]:
    """The provenance of ``run`` (default: the latest complete run): id, key, label, solver
    version, measurement date, written at, input files (names and SHA-256), detection settings
    and parameters."""
    with reading(url) as connection:
        run_id = resolve_run(connection, run)
        if run_id is None:
            raise RunNotFoundError("the store holds no complete run yet")
        row = connection.execute(text(
            "SELECT id, run_key, label, solver_version, measured_on, written_at, input_files, input_hashes, "
            "detection, parameters FROM runs WHERE id = :r"), {"r": run_id}).mappings().one()
    info = dict(row)
    for name in ("input_files", "input_hashes", "detection", "parameters"):
        if isinstance(info[name], str):  # SQLite through a text() query
            info[name] = json.loads(info[name])
    if isinstance(info["measured_on"], str):
        info["measured_on"] = date.fromisoformat(info["measured_on"])
    return info
