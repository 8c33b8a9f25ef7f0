"""Physical hotspots, campaigns and history.

- ``rankings`` holds ONE row per physical hotspot (line, track, first..last sleeper; all its
  directions and traffic classes summed, :mod:`trackdeg.network.ranking`), linked to its worst
  direction's section, with ``direction_count`` and ``worst_direction``;
- ``hotspots`` (one row per section) gain ``chainage_end_m``, ``length_m`` and
  ``coordinates``; ``tracks`` gain ``profile_coordinates``; ``runs`` gain ``measured_on`` (the
  campaign's measurement date), ``input_files`` (names and hashes) and ``detection`` (the
  detection settings);
- the view ``hotspot_ranking`` gains ``direction_count``, ``chainage_end_m``, ``length_m``
  and ``worst_direction``; ``network_ranking`` follows; the view ``hotspot_history`` is new.

Runs already in the store are migrated: their rankings are recomputed per physical hotspot
from their stored evaluations (the same function the writer uses), their chainage ends and
lengths taken from the stored section profiles (:mod:`trackdeg.store.physical`), and their
speeds rounded to 1e-6 km/h. The downgrade ranks every section on its own again (the
rankings of revision 0003) and drops what this revision added.

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-22
"""

from __future__ import annotations

import dataclasses
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

from trackdeg.network.physical import hotspot_length_m
from trackdeg.network.ranking import HotspotScore, rank_hotspots
from trackdeg.store.physical import physical_loads, rounded_speed_kmh, section_end_chainage

revision: str = "0004"
down_revision: str | None = "0003"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSONType = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")

# hotspot_ranking of revisions 0001-0003 (for the downgrade)
OLD_HOTSPOT_RANKING_SELECT = """
SELECT
    k.run_id AS run_id,
    k.rank AS rank,
    k.rank_in_line AS rank_in_line,
    k.rank_in_track AS rank_in_track,
    t.line_id AS line_id,
    t.track AS track,
    h.chainage_m AS chainage_m,
    h.first_sleeper AS first_sleeper,
    h.last_sleeper AS last_sleeper,
    h.n2 AS n_degraded,
    h.min_r AS min_r,
    h."baseline_stiffness_MN_per_m" AS "baseline_stiffness_MN_per_m",
    k.worst_traffic AS worst_traffic,
    k."mdd_J" AS "mdd_J",
    k."score_J_per_year" AS "score_J_per_year",
    k."score_rms_J_per_year" AS "score_rms_J_per_year",
    h.direction AS direction,
    h.n1 AS n1,
    h.n3 AS n3,
    h.hotspot_key AS hotspot_key,
    h.id AS hotspot_id,
    r.run_key AS run_key"""

OLD_FROM = """
FROM rankings AS k
JOIN hotspots AS h ON h.id = k.hotspot_id
JOIN tracks AS t ON t.id = h.track_id
JOIN runs AS r ON r.id = k.run_id
WHERE r.status = 'complete'
"""

HOTSPOT_RANKING_SQL = (
    "CREATE VIEW hotspot_ranking AS" + OLD_HOTSPOT_RANKING_SELECT + """,
    k.direction_count AS direction_count,
    h.chainage_end_m AS chainage_end_m,
    h.length_m AS length_m,
    k.worst_direction AS worst_direction""" + OLD_FROM
)
OLD_HOTSPOT_RANKING_SQL = "CREATE VIEW hotspot_ranking AS" + OLD_HOTSPOT_RANKING_SELECT + OLD_FROM

NETWORK_RANKING_TEMPLATE = """
CREATE VIEW network_ranking AS
WITH latest_track AS (
    SELECT
        t.id AS track_id,
        ROW_NUMBER() OVER (
            PARTITION BY t.line_id, t.track ORDER BY r.written_at DESC, r.id DESC
        ) AS recency
    FROM tracks AS t
    JOIN runs AS r ON r.id = t.run_id
    WHERE r.status = 'complete'
)
SELECT
    ROW_NUMBER() OVER (
        ORDER BY v."score_J_per_year" DESC, v.line_id, v.track, v.chainage_m, {tie}
    ) AS network_rank,
    v.*
FROM hotspot_ranking AS v
JOIN hotspots AS h ON h.id = v.hotspot_id
JOIN latest_track AS lt ON lt.track_id = h.track_id AND lt.recency = 1
"""
NETWORK_RANKING_SQL = NETWORK_RANKING_TEMPLATE.format(tie="v.last_sleeper")
OLD_NETWORK_RANKING_SQL = NETWORK_RANKING_TEMPLATE.format(tie="v.direction")

# Campaign order of a track's runs: by measurement date, runs without one first, then as written.
HOTSPOT_HISTORY_SQL = """
CREATE VIEW hotspot_history AS
WITH campaigns AS (
    SELECT
        t.id AS track_id,
        t.run_id AS run_id,
        t.line_id AS line_id,
        t.track AS track,
        r.measured_on AS measured_on,
        ROW_NUMBER() OVER (
            PARTITION BY t.line_id, t.track
            ORDER BY CASE WHEN r.measured_on IS NULL THEN 0 ELSE 1 END, r.measured_on, r.written_at, r.id
        ) AS campaign,
        COUNT(*) OVER (PARTITION BY t.line_id, t.track) AS n_campaigns
    FROM tracks AS t
    JOIN runs AS r ON r.id = t.run_id
    WHERE r.status = 'complete'
),
ranked AS (
    SELECT
        c.line_id AS line_id,
        c.track AS track,
        c.run_id AS run_id,
        c.campaign AS campaign,
        c.n_campaigns AS n_campaigns,
        h.first_sleeper AS first_sleeper,
        h.last_sleeper AS last_sleeper,
        k."score_J_per_year" AS "score_J_per_year",
        k.rank AS rank
    FROM rankings AS k
    JOIN hotspots AS h ON h.id = k.hotspot_id
    JOIN campaigns AS c ON c.track_id = h.track_id
)
SELECT
    a.line_id AS line_id,
    a.track AS track,
    a.first_sleeper AS first_sleeper,
    a.last_sleeper AS last_sleeper,
    c.campaign AS campaign,
    c.run_id AS run_id,
    c.measured_on AS measured_on,
    MIN(m.first_sleeper) AS matched_first_sleeper,
    MAX(m.last_sleeper) AS matched_last_sleeper,
    SUM(m."score_J_per_year") AS "score_J_per_year",
    MIN(m.rank) AS rank
FROM ranked AS a
JOIN campaigns AS c ON c.line_id = a.line_id AND c.track = a.track
LEFT JOIN ranked AS m
    ON m.run_id = c.run_id AND m.line_id = a.line_id AND m.track = a.track
    AND m.first_sleeper <= a.last_sleeper AND a.first_sleeper <= m.last_sleeper
WHERE a.campaign = a.n_campaigns
GROUP BY a.line_id, a.track, a.first_sleeper, a.last_sleeper, c.campaign, c.run_id, c.measured_on
"""

runs_t = sa.table("runs", sa.column("id"))
tracks_t = sa.table("tracks", sa.column("id"), sa.column("line_id"), sa.column("track"))
hotspots_t = sa.table(
    "hotspots", sa.column("id"), sa.column("run_id"), sa.column("track_id"), sa.column("hotspot_key"),
    sa.column("first_sleeper"), sa.column("last_sleeper"), sa.column("direction"), sa.column("chainage_m"),
    sa.column("n1"), sa.column("n2"), sa.column("chainage_end_m"), sa.column("length_m"),
)
evaluations_t = sa.table(
    "evaluations", sa.column("id"), sa.column("run_id"), sa.column("hotspot_id"), sa.column("traffic"),
    sa.column("mdd_J"), sa.column("rms_dd_J"), sa.column("axles_per_day"), sa.column("speed_kmh"),
)
profiles_t = sa.table("evaluation_profiles", sa.column("evaluation_id"), sa.column("chainage_m", JSONType))
rankings_t = sa.table(
    "rankings", sa.column("run_id"), sa.column("hotspot_id"), sa.column("rank"), sa.column("rank_in_line"),
    sa.column("rank_in_track"), sa.column("score_J_per_year"), sa.column("score_rms_J_per_year"),
    sa.column("worst_traffic"), sa.column("mdd_J"), sa.column("direction_count"), sa.column("worst_direction"),
)


def _drop_views() -> None:
    # hotspot_evaluations (0003) does not read hotspot_ranking; network_ranking does
    op.execute("DROP VIEW IF EXISTS hotspot_history")
    op.execute("DROP VIEW network_ranking")
    op.execute("DROP VIEW hotspot_ranking")


def _sections(bind: sa.engine.Connection, run_id: int) -> list[dict[str, Any]]:
    rows = bind.execute(
        sa.select(hotspots_t.c.id, hotspots_t.c.hotspot_key, hotspots_t.c.first_sleeper, hotspots_t.c.last_sleeper,
                  hotspots_t.c.direction, hotspots_t.c.chainage_m, hotspots_t.c.n1, hotspots_t.c.n2,
                  tracks_t.c.line_id, tracks_t.c.track)
        .join(tracks_t, tracks_t.c.id == hotspots_t.c.track_id)
        .where(hotspots_t.c.run_id == run_id)
    ).all()
    return [{"id": r.id, "key": r.hotspot_key, "first_sleeper": r.first_sleeper, "last_sleeper": r.last_sleeper,
             "direction": r.direction, "chainage_m": r.chainage_m, "n1": r.n1, "n2": r.n2, "line_id": r.line_id,
             "track": r.track} for r in rows]


def _evaluations(bind: sa.engine.Connection, run_id: int, keys: dict[int, str]) -> list[dict[str, Any]]:
    rows = bind.execute(
        sa.select(evaluations_t.c.hotspot_id, evaluations_t.c.traffic, evaluations_t.c.mdd_J,
                  evaluations_t.c.rms_dd_J, evaluations_t.c.axles_per_day)
        .where(evaluations_t.c.run_id == run_id).order_by(evaluations_t.c.id)
    ).all()
    return [{"section_key": keys[r.hotspot_id], "traffic": r.traffic, "mdd_J": r.mdd_J, "rms_dd_J": r.rms_dd_J,
             "axles_per_day": r.axles_per_day} for r in rows]


def _write_rankings(bind: sa.engine.Connection, run_id: int, ids: dict[str, int], scores: list[HotspotScore],
                    physical: bool) -> None:
    bind.execute(sa.delete(rankings_t).where(rankings_t.c.run_id == run_id))
    rows = []
    for s in scores:
        row = {"run_id": run_id, "hotspot_id": ids[s.hotspot], "rank": s.rank, "rank_in_line": s.rank_in_line,
               "rank_in_track": s.rank_in_track, "score_J_per_year": s.score_J_per_year,
               "score_rms_J_per_year": s.score_rms_J_per_year, "worst_traffic": s.worst_traffic,
               "mdd_J": s.worst_mdd_J}
        if physical:
            row.update(direction_count=s.direction_count, worst_direction=s.worst_direction)
        rows.append(row)
    if rows:
        bind.execute(sa.insert(rankings_t), rows)


def _rerank(physical: bool) -> None:
    """Every run's rankings recomputed (per physical hotspot, or per section for the
    downgrade); on the upgrade also the sections' chainage ends and lengths."""
    bind = op.get_bind()
    for run_id in bind.execute(sa.select(runs_t.c.id).order_by(runs_t.c.id)).scalars().all():
        sections = _sections(bind, run_id)
        ids = {s["key"]: s["id"] for s in sections}
        evaluations = _evaluations(bind, run_id, {s["id"]: s["key"] for s in sections})
        loads = physical_loads(sections, evaluations)
        if not physical:
            loads = [dataclasses.replace(ld, physical=None) for ld in loads]
        _write_rankings(bind, run_id, ids, rank_hotspots(loads), physical)
        if physical:
            _fill_ends(bind, sections)


def _fill_ends(bind: sa.engine.Connection, sections: list[dict[str, Any]]) -> None:
    """``chainage_end_m`` and ``length_m`` of the sections from their first stored profile
    (the ``down`` section's, exact, for every direction of a physical hotspot that has one)."""
    ends: dict[tuple[Any, ...], tuple[int, float, float]] = {}
    for s in sections:
        chainage = bind.execute(
            sa.select(profiles_t.c.chainage_m)
            .join(evaluations_t, evaluations_t.c.id == profiles_t.c.evaluation_id)
            .where(evaluations_t.c.hotspot_id == s["id"]).order_by(evaluations_t.c.id).limit(1)
        ).scalar_one_or_none()
        if not chainage:
            continue
        end, spacing = section_end_chainage(s["direction"], s["n1"], s["n2"], chainage)
        place = (s["line_id"], s["track"], s["first_sleeper"], s["last_sleeper"])
        exact = 0 if s["direction"] == "down" else 1
        if place not in ends or exact < ends[place][0]:
            ends[place] = (exact, end, spacing)
    for s in sections:
        found = ends.get((s["line_id"], s["track"], s["first_sleeper"], s["last_sleeper"]))
        if found is None:
            continue
        _, end, spacing = found
        bind.execute(sa.update(hotspots_t).where(hotspots_t.c.id == s["id"]).values(
            chainage_end_m=end, length_m=hotspot_length_m(s["chainage_m"], end, spacing)))


def _round_speeds() -> None:
    bind = op.get_bind()
    speeds: dict[float, list[int]] = defaultdict(list)
    for row in bind.execute(sa.select(evaluations_t.c.id, evaluations_t.c.speed_kmh)):
        if rounded_speed_kmh(row.speed_kmh) != row.speed_kmh:
            speeds[row.speed_kmh].append(row.id)
    for speed, ids in speeds.items():
        bind.execute(sa.update(evaluations_t).where(evaluations_t.c.id.in_(ids))
                     .values(speed_kmh=rounded_speed_kmh(speed)))


def _recount(physical: bool) -> None:
    """``runs.n_hotspots`` and ``tracks.n_hotspots`` as the writer of this revision stores them:
    physical hotspots (one ranking row each) or, for 0003, sections (one hotspots row each)."""
    if physical:
        op.execute("UPDATE runs SET n_hotspots = (SELECT COUNT(*) FROM rankings r WHERE r.run_id = runs.id)")
        op.execute("UPDATE tracks SET n_hotspots = (SELECT COUNT(*) FROM rankings r JOIN hotspots h "
                   "ON h.id = r.hotspot_id WHERE h.track_id = tracks.id)")
    else:
        op.execute("UPDATE runs SET n_hotspots = (SELECT COUNT(*) FROM hotspots h WHERE h.run_id = runs.id)")
        op.execute("UPDATE tracks SET n_hotspots = (SELECT COUNT(*) FROM hotspots h WHERE h.track_id = tracks.id)")


def upgrade() -> None:
    """Add the columns, migrate the runs, recreate the views."""
    _drop_views()
    op.add_column("runs", sa.Column("measured_on", sa.Date(), nullable=True))
    op.add_column("runs", sa.Column("input_files", JSONType, nullable=True))
    op.add_column("runs", sa.Column("detection", JSONType, nullable=True))
    op.add_column("tracks", sa.Column("profile_coordinates", JSONType, nullable=True))
    op.add_column("hotspots", sa.Column("chainage_end_m", sa.Double(), nullable=True))
    op.add_column("hotspots", sa.Column("length_m", sa.Double(), nullable=True))
    op.add_column("hotspots", sa.Column("coordinates", JSONType, nullable=True))
    op.add_column("rankings", sa.Column("direction_count", sa.Integer(), nullable=True))
    op.add_column("rankings", sa.Column("worst_direction", sa.String(16), nullable=True))
    _rerank(physical=True)
    _recount(physical=True)
    _round_speeds()
    op.execute(HOTSPOT_RANKING_SQL)
    op.execute(NETWORK_RANKING_SQL)
    op.execute(HOTSPOT_HISTORY_SQL)


def downgrade() -> None:
    """Rank every section on its own again, drop the columns, restore the views of 0003."""
    _drop_views()
    _rerank(physical=False)
    _recount(physical=False)
    for table, column in (("rankings", "worst_direction"), ("rankings", "direction_count"),
                          ("hotspots", "coordinates"), ("hotspots", "length_m"), ("hotspots", "chainage_end_m"),
                          ("tracks", "profile_coordinates"), ("runs", "detection"), ("runs", "input_files"),
                          ("runs", "measured_on")):
        op.drop_column(table, column)
    op.execute(OLD_HOTSPOT_RANKING_SQL)
    op.execute(OLD_NETWORK_RANKING_SQL)
