"""Per evaluation the solver's sleeper harmonics and raw error estimate; the
``hotspot_evaluations`` view.

The pipeline fixes the sleeper harmonics nh once per group of alike sections and checks every
solve (``trackdeg.network.harmonic_groups``): ``evaluations.sleeper_harmonics`` [-] is the nh a
result was solved with, ``evaluations.error_estimate`` [-] the solver's relative error estimate
as it came (quadrature + harmonic truncation + period length; may be infinite, where
``achieved_tolerance`` holds 0), next to the existing ``converged`` (estimate within the
tolerance). Both are NULL for evaluations stored before this revision.

``hotspot_evaluations``: one row per hotspot x traffic class of complete runs, with where the
hotspot is and how well its solve converged.

Revision ID: 0003
Revises: 0002
Create Date: 2027-01-18
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0003"
down_revision: str | None = "0002"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

HOTSPOT_EVALUATIONS_SQL = """
CREATE VIEW hotspot_evaluations AS
SELECT
    t.line_id AS line_id,
    t.track AS track,
    h.chainage_m AS chainage_m,
    h.first_sleeper AS first_sleeper,
    h.last_sleeper AS last_sleeper,
    h.direction AS direction,
    e.traffic AS traffic,
    e.speed_kmh AS speed_kmh,
    e."rms_J" AS "rms_J",
    e."mdd_J" AS "mdd_J",
    e.converged AS converged,
    e.achieved_tolerance AS achieved_tolerance,
    e.error_estimate AS error_estimate,
    e.sleeper_harmonics AS sleeper_harmonics,
    e.run_id AS run_id,
    h.hotspot_key AS hotspot_key
FROM evaluations AS e
JOIN hotspots AS h ON h.id = e.hotspot_id
JOIN tracks AS t ON t.id = h.track_id
JOIN runs AS r ON r.id = e.run_id
WHERE r.status = 'complete'
"""


def upgrade() -> None:
    """Add the two columns (nullable: older rows have neither) and create the view."""
    op.add_column("evaluations", sa.Column("sleeper_harmonics", sa.Integer(), nullable=True))
    op.add_column("evaluations", sa.Column("error_estimate", sa.Double(), nullable=True))
    op.execute(HOTSPOT_EVALUATIONS_SQL)


def downgrade() -> None:
    """Drop the view, then the two columns."""
    op.execute("DROP VIEW hotspot_evaluations")
    op.drop_column("evaluations", "error_estimate")
    op.drop_column("evaluations", "sleeper_harmonics")
