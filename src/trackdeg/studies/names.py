"""The names of the studies, without importing any numerics (the CLI builds its help from
them; :data:`trackdeg.studies.registry.STUDIES` holds one study per name, in this order)."""

from __future__ import annotations

#: The studies of §3 in Sadri, Lu & Steenbergen (2019), by ``trackdeg study`` name, in figure order.
STUDY_NAMES: tuple[str, ...] = (
    "convergence",
    "damping-benchmark",
    "stiffness-ratio",
    "degraded-count",
    "subgrade",
    "parameters",
    "design-chart",
)
