"""The nightly network-wide ranking as a Prefect deployment.

``python flows/deploy.py serve [--profile ... --operations ... --db ... --out ... --dask ...]``
serves the deployment from this process (no work pool needed; stopping it pauses the
schedule). ``python flows/deploy.py deploy --pool trackdeg-process`` registers it with the
Prefect server at ``PREFECT_API_URL`` for a process work pool, code taken from this
repository (the docker-compose ``deploy`` service does this). Both need a Prefect API.

:func:`nightly_deployment` builds the deployment object without a server (tests check its
schedule and parameters).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from trackdeg.orchestration.flow import rank_network

#: Name of the deployment (``rank-network/nightly-network-ranking``).
DEPLOYMENT_NAME = "nightly-network-ranking"
#: Every night at 02:00 (server time zone, UTC by default), after the day's measurement upload.
NIGHTLY_CRON = "0 2 * * *"
#: The process work pool of docker-compose's worker.
WORK_POOL = "trackdeg-process"
#: Where docker-compose mounts the network's measurement files and the recordings volume.
DEFAULT_PARAMETERS: dict[str, Any] = {
    "profile": "/data/network/profile.csv",
    "operations": "/data/network/operations.csv",
    "db_url": None,  # TRACKDEG_DB_URL of the worker
    "out_dir": "/recordings",
    "dask_address": None,  # TRACKDEG_DASK_ADDRESS of the worker, else local threads
    "label": "nightly",
}
#: The repository root: the code the process worker runs.
REPO_ROOT = Path(__file__).resolve().parents[1]
ENTRYPOINT = "flows/rank_network.py:rank_network"


def nightly_parameters(**overrides: Any) -> dict[str, Any]:
    """:data:`DEFAULT_PARAMETERS` with ``overrides`` (``None`` values are dropped from the overrides)."""
    unknown = set(overrides) - set(DEFAULT_PARAMETERS)
    if unknown:
        raise TypeError(f"unknown flow parameter(s) {sorted(unknown)}; valid: {sorted(DEFAULT_PARAMETERS)}")
    return {**DEFAULT_PARAMETERS, **{k: v for k, v in overrides.items() if v is not None}}


def nightly_deployment(**overrides: Any) -> Any:
    """The nightly deployment (a ``RunnerDeployment``; needs no server to build)."""
    return rank_network.to_deployment(
        name=DEPLOYMENT_NAME,
        cron=NIGHTLY_CRON,
        parameters=nightly_parameters(**overrides),
        tags=["trackdeg", "nightly"],
        description="Network-wide hotspot ranking from the latest measurement files.",
    )


def deploy(pool: str = WORK_POOL, **overrides: Any) -> Any:
    """Register the nightly deployment for the process work pool ``pool`` (needs ``PREFECT_API_URL``)."""
    source = rank_network.from_source(source=str(REPO_ROOT), entrypoint=ENTRYPOINT)
    return source.deploy(name=DEPLOYMENT_NAME, work_pool_name=pool, cron=NIGHTLY_CRON,
                         parameters=nightly_parameters(**overrides), tags=["trackdeg", "nightly"])


def main(argv: list[str] | None = None) -> None:
    """``serve`` or ``deploy`` the nightly deployment."""
    from prefect import serve

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=["serve", "deploy"])
    parser.add_argument("--pool", default=WORK_POOL, help="work pool (deploy)")
    for name in ("profile", "operations", "db_url", "out_dir", "dask_address"):
        parser.add_argument(f"--{name.replace('_', '-')}", dest=name, default=None)
    args = parser.parse_args(argv)
    overrides = {k: getattr(args, k) for k in ("profile", "operations", "db_url", "out_dir", "dask_address")}
    if args.action == "serve":
        serve(nightly_deployment(**overrides))
    else:
        deploy(args.pool, **overrides)


if __name__ == "__main__":
    main()
