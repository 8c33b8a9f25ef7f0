"""Thin entry points of the ``rank-network`` deployment.

The flow lives in :mod:`trackdeg.orchestration.flow` (importable wherever trackdeg is installed,
including on Dask workers) and the deployment in :mod:`trackdeg.orchestration.deployment`
(``trackdeg deploy`` / ``trackdeg serve``); :mod:`flows.rank_network` re-exports the flow as the
file entrypoint ``flows/rank_network.py:rank_network`` and :mod:`flows.deploy` re-exports the
deployment's functions.
"""
