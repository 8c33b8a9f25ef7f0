"""Prefect flow definitions and the deployment script of trackdeg.

The flow itself lives in :mod:`trackdeg.orchestration.flow` (importable wherever trackdeg is installed,
including on Dask workers); :mod:`flows.rank_network` re-exports it as the deployment
entrypoint ``flows/rank_network.py:rank_network`` and :mod:`flows.deploy` defines the nightly
deployment.
"""
