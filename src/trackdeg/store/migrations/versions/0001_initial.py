"""The initial store: runs, tracks, hotspots, evaluations, profiles, rankings and the
``hotspot_ranking`` view.

Revision ID: 0001
Revises:
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op
from sqlalchemy.dialects import postgresql

revision: str = "0001"
down_revision: str | None = None
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

JSONType = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")

# The view as created by this revision (a later revision that changes it writes its own copy).
HOTSPOT_RANKING_SQL = """
CREATE VIEW hotspot_ranking AS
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
    r.run_key AS run_key
FROM rankings AS k
JOIN hotspots AS h ON h.id = k.hotspot_id
JOIN tracks AS t ON t.id = h.track_id
JOIN runs AS r ON r.id = k.run_id
WHERE r.status = 'complete'
"""


def upgrade() -> None:
    """Create the tables and the view."""
    op.create_table(
        "runs",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("run_key", sa.String(64), nullable=False),
        sa.Column("status", sa.String(16), nullable=False),
        sa.Column("solver_version", sa.String(64), nullable=False),
        sa.Column("label", sa.String(200), nullable=True),
        sa.Column("parameters", JSONType, nullable=False),
        sa.Column("input_hashes", JSONType, nullable=False),
        sa.Column("timings", JSONType, nullable=False),
        sa.Column("started_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("finished_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("written_at", sa.DateTime(timezone=True), nullable=True),
        sa.Column("write_s", sa.Double(), nullable=True),
        sa.Column("n_tracks", sa.Integer(), nullable=False),
        sa.Column("n_hotspots", sa.Integer(), nullable=False),
        sa.Column("n_evaluations", sa.Integer(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_runs"),
        sa.UniqueConstraint("run_key", name="uq_runs_run_key"),
        sa.CheckConstraint("status IN ('writing', 'complete')", name="ck_runs_status"),
    )
    op.create_table(
        "tracks",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("line_id", sa.String(100), nullable=False),
        sa.Column("track", sa.String(100), nullable=False),
        sa.Column("length_m", sa.Double(), nullable=False),
        sa.Column("n_sleepers", sa.Integer(), nullable=False),
        sa.Column("stiffness_mean_MN_per_m", sa.Double(), nullable=False),
        sa.Column("stiffness_cov", sa.Double(), nullable=False),
        sa.Column("share_degraded", sa.Double(), nullable=False),
        sa.Column("n_hotspots", sa.Integer(), nullable=False),
        sa.Column("profile_step", sa.Integer(), nullable=False),
        sa.Column("profile_chainage_m", JSONType, nullable=False),
        sa.Column("profile_stiffness_MN_per_m", JSONType, nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_tracks"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_tracks_run_id_runs", ondelete="CASCADE"),
        sa.UniqueConstraint("run_id", "line_id", "track", name="uq_tracks_run_id_line_id_track"),
    )
    op.create_table(
        "hotspots",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("track_id", sa.Integer(), nullable=False),
        sa.Column("hotspot_key", sa.String(200), nullable=False),
        sa.Column("first_sleeper", sa.Integer(), nullable=False),
        sa.Column("last_sleeper", sa.Integer(), nullable=False),
        sa.Column("chainage_m", sa.Double(), nullable=False),
        sa.Column("n1", sa.Integer(), nullable=False),
        sa.Column("n2", sa.Integer(), nullable=False),
        sa.Column("n3", sa.Integer(), nullable=False),
        sa.Column("r_values", JSONType, nullable=False),
        sa.Column("min_r", sa.Double(), nullable=False),
        sa.Column("baseline_stiffness_MN_per_m", sa.Double(), nullable=False),
        sa.Column("direction", sa.String(16), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_hotspots"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_hotspots_run_id_runs", ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["track_id"], ["tracks.id"], name="fk_hotspots_track_id_tracks", ondelete="CASCADE"),
        sa.UniqueConstraint("run_id", "hotspot_key", name="uq_hotspots_run_id_hotspot_key"),
        sa.CheckConstraint("direction IN ('up', 'down')", name="ck_hotspots_direction"),
        sa.CheckConstraint("n2 >= 1 AND n1 >= 0 AND n3 >= 0", name="ck_hotspots_section_counts"),
    )
    op.create_index("ix_hotspots_track_id", "hotspots", ["track_id"])
    op.create_table(
        "evaluations",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("hotspot_id", sa.Integer(), nullable=False),
        sa.Column("traffic", sa.String(100), nullable=False),
        sa.Column("speed_kmh", sa.Double(), nullable=False),
        sa.Column("unsprung_mass_kg", sa.Double(), nullable=False),
        sa.Column("wheel_load_kN", sa.Double(), nullable=False),
        sa.Column("axles_per_day", sa.Double(), nullable=False),
        sa.Column("rms_J", sa.Double(), nullable=False),
        sa.Column("mdd_J", sa.Double(), nullable=False),
        sa.Column("mdd_index", sa.Integer(), nullable=False),
        sa.Column("mdd_sleeper", sa.Integer(), nullable=False),
        sa.Column("mdd_chainage_m", sa.Double(), nullable=False),
        sa.Column("rms_dd_J", sa.Double(), nullable=False),
        sa.Column("dd_degraded_J", sa.Double(), nullable=False),
        sa.Column("uniform_energy_J", sa.Double(), nullable=False),
        sa.Column("converged", sa.Boolean(), nullable=False),
        sa.Column("achieved_tolerance", sa.Double(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_evaluations"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_evaluations_run_id_runs", ondelete="CASCADE"),
        sa.ForeignKeyConstraint(
            ["hotspot_id"],
            ["hotspots.id"],
            name="fk_evaluations_hotspot_id_hotspots",
            ondelete="CASCADE",
        ),
        sa.UniqueConstraint("hotspot_id", "traffic", name="uq_evaluations_hotspot_id_traffic"),
    )
    op.create_index("ix_evaluations_run_id", "evaluations", ["run_id"])
    op.create_table(
        "evaluation_profiles",
        sa.Column("evaluation_id", sa.Integer(), nullable=False),
        sa.Column("sleeper", JSONType, nullable=False),
        sa.Column("chainage_m", JSONType, nullable=False),
        sa.Column("energy_J", JSONType, nullable=False),
        sa.Column("dd_J", JSONType, nullable=False),
        sa.PrimaryKeyConstraint("evaluation_id", name="pk_evaluation_profiles"),
        sa.ForeignKeyConstraint(
            ["evaluation_id"],
            ["evaluations.id"],
            name="fk_evaluation_profiles_evaluation_id_evaluations",
            ondelete="CASCADE",
        ),
    )
    op.create_table(
        "rankings",
        sa.Column("id", sa.Integer(), primary_key=True, autoincrement=True),
        sa.Column("run_id", sa.Integer(), nullable=False),
        sa.Column("hotspot_id", sa.Integer(), nullable=False),
        sa.Column("rank", sa.Integer(), nullable=False),
        sa.Column("rank_in_line", sa.Integer(), nullable=False),
        sa.Column("rank_in_track", sa.Integer(), nullable=False),
        sa.Column("score_J_per_year", sa.Double(), nullable=False),
        sa.Column("score_rms_J_per_year", sa.Double(), nullable=False),
        sa.Column("worst_traffic", sa.String(100), nullable=False),
        sa.Column("mdd_J", sa.Double(), nullable=False),
        sa.PrimaryKeyConstraint("id", name="pk_rankings"),
        sa.ForeignKeyConstraint(["run_id"], ["runs.id"], name="fk_rankings_run_id_runs", ondelete="CASCADE"),
        sa.ForeignKeyConstraint(
            ["hotspot_id"],
            ["hotspots.id"],
            name="fk_rankings_hotspot_id_hotspots",
            ondelete="CASCADE",
        ),
        sa.UniqueConstraint("run_id", "rank", name="uq_rankings_run_id_rank"),
    )
    op.create_index("ix_rankings_hotspot_id", "rankings", ["hotspot_id"], unique=True)
    op.execute(HOTSPOT_RANKING_SQL)


def downgrade() -> None:
    """Drop the view and the tables."""
    op.execute("DROP VIEW hotspot_ranking")
    op.drop_index("ix_rankings_hotspot_id", table_name="rankings")
    op.drop_table("rankings")
    op.drop_table("evaluation_profiles")
    op.drop_index("ix_evaluations_run_id", table_name="evaluations")
    op.drop_table("evaluations")
    op.drop_index("ix_hotspots_track_id", table_name="hotspots")
    op.drop_table("hotspots")
    op.drop_table("tracks")
    op.drop_table("runs")
