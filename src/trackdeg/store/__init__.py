"""The hotspot store: runs, tracks, hotspots, evaluations, dissipation profiles and rankings in
SQLite (default, embedded) or PostgreSQL, with packaged Alembic migrations.

Write API (the pipeline): :func:`write_run` with :class:`RunInput`, :class:`TrackSummaryInput`,
:class:`HotspotInput` and the evaluations (:class:`trackdeg.network.evaluation.Evaluation`, the
one evaluation type), optionally the run's ranking (:func:`rank`, computed once per run);
returns :class:`RunOutcome`.
Read API: :func:`hotspots` (the ``hotspot_ranking`` view as a DataFrame), :func:`runs`,
:func:`evaluations` (with the per-support profiles on request), :func:`network_hotspots` (the
``network_ranking`` view: every track from its latest run, ranked together).
Schema: :func:`upgrade`, :func:`downgrade`. See ``docs/STORE.md``.

Every function takes the store URL first; ``None`` means the configured store
(:func:`trackdeg.io.settings.resolve_db_url`: ``TRACKDEG_DB_URL``, else ``sqlite:///trackdeg.db``).

Importing this package imports SQLAlchemy and pandas; the solver never imports it.
"""

from trackdeg.errors import (
    RunNotFoundError,
    StoreConnectionError,
    StoreError,
    StoreFileError,
    StoreInputError,
    StoreSchemaError,
    StoreURLError,
)
from trackdeg.store.inputs import (
    HotspotInput,
    RunInput,
    RunOutcome,
    TrackSummaryInput,
    compute_run_key,
)
from trackdeg.store.migrate import downgrade, head_revision, upgrade
from trackdeg.store.models import (
    HOTSPOT_RANKING_COLUMNS,
    HOTSPOT_RANKING_VIEW,
    NETWORK_RANKING_COLUMNS,
    NETWORK_RANKING_VIEW,
)
from trackdeg.store.read import evaluations, hotspots, network_hotspots, runs
from trackdeg.store.write import rank, write_run

__all__ = [
    "HOTSPOT_RANKING_COLUMNS",
    "HOTSPOT_RANKING_VIEW",
    "NETWORK_RANKING_COLUMNS",
    "NETWORK_RANKING_VIEW",
    "HotspotInput",
    "RunInput",
    "RunNotFoundError",
    "RunOutcome",
    "StoreConnectionError",
    "StoreError",
    "StoreFileError",
    "StoreInputError",
    "StoreSchemaError",
    "StoreURLError",
    "TrackSummaryInput",
    "compute_run_key",
    "downgrade",
    "evaluations",
    "head_revision",
    "hotspots",
    "network_hotspots",
    "rank",
    "runs",
    "upgrade",
    "write_run",
]
