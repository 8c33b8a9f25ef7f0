"""``trackdeg deploy`` and ``trackdeg serve``: the nightly ranking as a Prefect deployment.

``trackdeg deploy [--db URL] [--out DIR] [--dask ADDR] [--cron CRON] [--pool NAME] PROFILE OPERATIONS``
registers ``rank-network/nightly-network-ranking`` on the Prefect server at ``PREFECT_API_URL``
for a process work pool, creating the pool if it is missing; then ``prefect worker start
--pool NAME`` runs it. ``trackdeg serve`` (the same options but ``--pool``) serves it from this
process instead, until interrupted. ``--db``, ``--out`` and ``--dask`` mean what they mean for
``trackdeg run``. A store URL with a password is saved into a Prefect Secret block
(``--db-secret``) and the deployment's parameters name only that block: the password is never a
flow parameter (:mod:`trackdeg.orchestration.deployment`).

No ``PREFECT_API_URL`` (both need a Prefect server: its scheduler starts the nightly runs), a
server that does not answer, an invalid ``--cron`` or a pool of another type: one message, exit
code 2.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer

from trackdeg.cli.app import app, fail
from trackdeg.cli.options import (
    DEFAULT_HALF_WINDOW,
    DEFAULT_MERGE_GAP,
    DEFAULT_THRESHOLD,
    MeasuredOnOpt,
    MergeGapOpt,
    ModeOpt,
    ThresholdOpt,
    WindowOpt,
    detection_settings,
    measured_date,
)

#: Defaults shown in the help (the values of trackdeg.orchestration.deployment, which imports Prefect).
DEFAULT_CRON = "0 2 * * *"
DEFAULT_POOL = "trackdeg-process"
DEFAULT_SECRET = "trackdeg-store-url"
DEFAULT_LABEL = "nightly"

ProfileArg = Annotated[Path, typer.Argument(help="Profile file as the worker sees it (made absolute).",
                                            show_default=False)]
OperationsArg = Annotated[Path, typer.Argument(help="Operations file as the worker sees it (made absolute).",
                                               show_default=False)]
DbOpt = Annotated[str | None, typer.Option(
    "--db", help="Store URL. With a password it is saved into the Secret block --db-secret and only the block's "
    "name goes into the flow parameters; default: the worker's TRACKDEG_DB_URL.", show_default=False)]
OutOpt = Annotated[Path | None, typer.Option("--out", help="Folder for the recordings on the worker (made "
                                             "absolute); default /recordings.", show_default=False)]
DaskOpt = Annotated[str | None, typer.Option("--dask", help="Dask scheduler address (tcp://host:8786) the flow "
                                             "solves on; default: the worker's TRACKDEG_DASK_ADDRESS, else local.",
                                             show_default=False)]
CronOpt = Annotated[str, typer.Option("--cron", help="Schedule, cron syntax, UTC.")]
LabelOpt = Annotated[str, typer.Option("--label", help="Free text stored with every run.")]
SecretOpt = Annotated[str, typer.Option("--db-secret", help="Name of the Prefect Secret block for a --db URL "
                                        "with a password.")]


def _plan(profile: Path, operations: Path, db: str | None, out: Path | None, dask: str | None, cron: str,
          label: str, secret: str, detection: Any = None, measured_on: Any = None) -> Any:
    from trackdeg.cli.run import configure_prefect_environment

    configure_prefect_environment()
    from trackdeg.orchestration.deployment import plan_deployment

    for path in (profile, operations):
        if not path.is_file():
            typer.echo(f"note: {path.absolute()} is not a file here; the worker must see it there", err=True)
    return plan_deployment(profile, operations, db=db, out=out, dask=dask, cron=cron, label=label,
                           secret_name=secret, detection=detection, measured_on=measured_on)


@app.command("deploy")
def deploy_command(profile: ProfileArg, operations: OperationsArg, db: DbOpt = None, out: OutOpt = None,
                   dask: DaskOpt = None, cron: CronOpt = DEFAULT_CRON,
                   pool: Annotated[str, typer.Option("--pool", help="Process work pool (created if "
                                                     "missing); start its worker with "
                                                     "'prefect worker start --pool NAME'.")] = DEFAULT_POOL,
                   label: LabelOpt = DEFAULT_LABEL, db_secret: SecretOpt = DEFAULT_SECRET,
                   threshold: ThresholdOpt = DEFAULT_THRESHOLD, window: WindowOpt = DEFAULT_HALF_WINDOW,
                   merge_gap: MergeGapOpt = DEFAULT_MERGE_GAP, mode: ModeOpt = "idealised",
                   measured_on: MeasuredOnOpt = None) -> None:
    """Register the nightly deployment rank-network/nightly-network-ranking on the Prefect server at
    PREFECT_API_URL for a process work pool (created if missing); idempotent."""
    from trackdeg.errors import DeploymentError

    detection, day = detection_settings(threshold, window, merge_gap, mode), measured_date(measured_on)
    try:
        plan = _plan(profile, operations, db, out, dask, cron, label, db_secret, detection, day)
        from trackdeg.orchestration.deployment import DEPLOYMENT_NAME, api_url, deploy

        outcome = deploy(plan, pool)
    except DeploymentError as exc:
        raise fail(str(exc)) from None
    typer.echo(f"deployment rank-network/{DEPLOYMENT_NAME} ({outcome.deployment_id}) on {api_url()}, "
               f"cron '{plan.cron}' UTC, work pool {outcome.pool!r}"
               f"{' (created)' if outcome.pool_created else ''}")
    if outcome.secret_name is not None:
        typer.echo(f"store URL saved in the Secret block {outcome.secret_name!r} (parameter db_url_secret)")
    typer.echo(f"start a worker:  prefect worker start --pool {outcome.pool}")
    typer.echo(f"run it now:      prefect deployment run rank-network/{DEPLOYMENT_NAME}")


@app.command("serve")
def serve_command(profile: ProfileArg, operations: OperationsArg, db: DbOpt = None, out: OutOpt = None,
                  dask: DaskOpt = None, cron: CronOpt = DEFAULT_CRON, label: LabelOpt = DEFAULT_LABEL,
                  db_secret: SecretOpt = DEFAULT_SECRET, threshold: ThresholdOpt = DEFAULT_THRESHOLD,
                  window: WindowOpt = DEFAULT_HALF_WINDOW, merge_gap: MergeGapOpt = DEFAULT_MERGE_GAP,
                  mode: ModeOpt = "idealised", measured_on: MeasuredOnOpt = None) -> None:
    """Serve the nightly deployment from this process (no work pool) on the Prefect server at
    PREFECT_API_URL until interrupted; stopping pauses it."""
    from trackdeg.errors import DeploymentError

    detection, day = detection_settings(threshold, window, merge_gap, mode), measured_date(measured_on)
    try:
        plan = _plan(profile, operations, db, out, dask, cron, label, db_secret, detection, day)
        from trackdeg.orchestration.deployment import serve

        serve(plan)
    except DeploymentError as exc:
        raise fail(str(exc)) from None
