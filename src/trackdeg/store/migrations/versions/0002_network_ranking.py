"""The ``network_ranking`` view: the network as it stands, every track from its latest run.

Lines may be assessed in different runs (a line re-measured this month, the others last
year). ``network_ranking`` takes each (line_id, track) from the latest complete run that holds
it, and ranks all those hotspots together by score: ``network_rank`` 1..n (ties by line, track
and chainage). Its other columns are those of ``hotspot_ranking``.

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-14
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

NETWORK_RANKING_SQL = """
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
        ORDER BY v."score_J_per_year" DESC, v.line_id, v.track, v.chainage_m, v.direction
    ) AS network_rank,
    v.*
FROM hotspot_ranking AS v
JOIN hotspots AS h ON h.id = v.hotspot_id
JOIN latest_track AS lt ON lt.track_id = h.track_id AND lt.recency = 1
"""


def upgrade() -> None:
    """Create the view."""
    op.execute(NETWORK_RANKING_SQL)


def downgrade() -> None:
    """Drop the view."""
    op.execute("DROP VIEW network_ranking")
