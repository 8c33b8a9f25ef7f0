"""Entrypoint ``flows/rank_network.py:rank_network`` of the deployments (``prefect.yaml``,
:mod:`flows.deploy`): the ``rank-network`` flow of :mod:`trackdeg.orchestration.flow`, re-exported.

Run it directly: ``python flows/rank_network.py PROFILE OPERATIONS [DB_URL] [OUT_DIR]``
(or better ``trackdeg run``, which adds a progress bar).
"""

from __future__ import annotations

import sys

from trackdeg.orchestration.flow import evaluate_task, ingest_task, rank_network, recordings_task, store_task

__all__ = ["evaluate_task", "ingest_task", "rank_network", "recordings_task", "store_task"]

if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) < 2:
        sys.exit("usage: python flows/rank_network.py PROFILE OPERATIONS [DB_URL] [OUT_DIR]")
    rank_network(args[0], args[1], *args[2:4])
