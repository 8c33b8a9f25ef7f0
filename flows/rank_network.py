"""File entrypoint ``flows/rank_network.py:rank_network`` of the ``rank-network`` flow, for
deployments made with Prefect's own tools from a checkout of this repository: the flow of
:mod:`trackdeg.orchestration.flow`, re-exported.

``trackdeg deploy`` does not need this file: it registers the flow by its module path,
``trackdeg.orchestration.flow.rank_network``, which a worker imports from the installed trackdeg.
To run the flow once, use ``trackdeg run PROFILE OPERATIONS``.
"""

from __future__ import annotations

from trackdeg.orchestration.flow import evaluate_task, ingest_task, rank_network, recordings_task, store_task

__all__ = ["evaluate_task", "ingest_task", "rank_network", "recordings_task", "store_task"]
