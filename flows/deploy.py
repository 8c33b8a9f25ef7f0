"""The nightly deployment ``rank-network/nightly-network-ranking``, for Python callers.

The command is ``trackdeg deploy [--db URL] [--out DIR] [--dask ADDR] [--cron CRON] [--pool NAME]
PROFILE OPERATIONS`` (register it on the server at ``PREFECT_API_URL`` for a process work pool,
creating the pool if missing) or ``trackdeg serve ...`` (serve it from this process); see
``docs/DEPLOYMENT.md``. Everything lives in :mod:`trackdeg.orchestration.deployment`; this module
only re-exports it, e.g. :func:`nightly_deployment`, which builds the deployment without a server.
"""

from __future__ import annotations

from trackdeg.orchestration.deployment import (
    DEFAULT_PARAMETERS,
    DEFAULT_SECRET_BLOCK,
    DEPLOYMENT_NAME,
    NIGHTLY_CRON,
    WORK_POOL,
    DeploymentPlan,
    deploy,
    nightly_deployment,
    nightly_parameters,
    plan_deployment,
    serve,
)

__all__ = [
    "DEFAULT_PARAMETERS",
    "DEFAULT_SECRET_BLOCK",
    "DEPLOYMENT_NAME",
    "NIGHTLY_CRON",
    "WORK_POOL",
    "DeploymentPlan",
    "deploy",
    "nightly_deployment",
    "nightly_parameters",
    "plan_deployment",
    "serve",
]
