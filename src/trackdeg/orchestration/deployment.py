"""The nightly deployment ``rank-network/nightly-network-ranking``: registered on a Prefect
server for a process work pool (``trackdeg deploy``) or served from this process
(``trackdeg serve``).

What gets registered (:func:`plan_deployment` decides it, without a server):

- the flow ``rank-network`` (:mod:`trackdeg.orchestration.flow`) by its **module path**
  ``trackdeg.orchestration.flow.rank_network``: a process worker imports it from the installed
  trackdeg, so it needs no copy of this repository and no pull steps;
- the cron schedule (default :data:`NIGHTLY_CRON`, UTC);
- the flow parameters ``profile``, ``operations`` (absolute paths, as the worker must see
  them), ``out_dir``, ``dask_address``, ``label`` and the store: a URL **without** a password
  goes as ``db_url``; a URL **with** one is saved into a Prefect ``Secret`` block
  (:data:`DEFAULT_SECRET_BLOCK` unless named otherwise) and the parameters carry only that
  block's name, ``db_url_secret``, which the flow resolves when it runs. No ``--db`` at all
  leaves both unset: the flow then uses the worker's ``TRACKDEG_DB_URL``. So the password is
  never a flow parameter, and never shown by the Prefect UI or stored in ``flow_run.parameters``.

:func:`deploy` also creates the process work pool if it is missing (read, then create; an
existing process pool is kept as it is), so ``trackdeg deploy`` followed by
``prefect worker start --pool NAME`` is all a server needs. Registering again updates the
deployment in place (same id): every step is idempotent.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import date
from pathlib import Path
from typing import Any

from trackdeg.errors import DeploymentError
from trackdeg.io.settings import mask_url, url_has_password
from trackdeg.network.detection import DetectionSettings

#: Name of the deployment (``rank-network/nightly-network-ranking``).
DEPLOYMENT_NAME = "nightly-network-ranking"
#: Every night at 02:00 UTC, after the day's measurement upload.
NIGHTLY_CRON = "0 2 * * *"
#: The process work pool (docker-compose's worker polls it).
WORK_POOL = "trackdeg-process"
#: The type of work pool :func:`deploy` creates.
WORK_POOL_TYPE = "process"
#: Name of the Prefect Secret block that holds a store URL with a password.
DEFAULT_SECRET_BLOCK = "trackdeg-store-url"
#: Tags of the deployment.
TAGS = ("trackdeg", "nightly")
#: The deployment's description.
DESCRIPTION = "Network-wide hotspot ranking from the latest measurement files."
#: Parameters of the deployment unless overridden: docker-compose's mounts; no store URL (the
#: worker's ``TRACKDEG_DB_URL``), no Dask address (the worker's ``TRACKDEG_DASK_ADDRESS``).
DEFAULT_PARAMETERS: dict[str, Any] = {
    "profile": "/data/network/profile.csv",
    "operations": "/data/network/operations.csv",
    "db_url": None,
    "out_dir": "/recordings",
    "dask_address": None,
    "label": "nightly",
}

def _flow_parameter_names() -> set[str]:
    from trackdeg.orchestration.flow import rank_network

    return set(rank_network.parameters.properties)


def nightly_parameters(**overrides: Any) -> dict[str, Any]:
    """:data:`DEFAULT_PARAMETERS` updated with ``overrides`` (``None`` values dropped).

    Raises
    ------
    TypeError
        An override is no parameter of the ``rank-network`` flow.
    DeploymentError
        ``db_url`` carries a password (pass it through a Secret block: :func:`plan_deployment`).
    """
    given = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(given) - _flow_parameter_names()
    if unknown:
        raise TypeError(f"unknown flow parameter(s) {sorted(unknown)}; valid: {sorted(_flow_parameter_names())}")
    db_url = given.get("db_url")
    if db_url is not None and url_has_password(db_url):
        raise DeploymentError(f"db_url {mask_url(db_url)} carries a password: flow parameters are stored in "
                              "clear by Prefect; save the URL in a Secret block and pass db_url_secret instead")
    return {**DEFAULT_PARAMETERS, **given}


@dataclass(frozen=True)
class DeploymentPlan:
    """What :func:`deploy` / :func:`serve` register: the flow parameters, the schedule and, for a
    store URL with a password, the Secret block to save first.

    Attributes
    ----------
    parameters : dict
        The flow parameters (never a password).
    cron : str
        The schedule (cron syntax, UTC).
    secret_name : str or None
        The Secret block to save ``secret_value`` into (``None``: nothing to save).
    secret_value : str or None
        The store URL with its password (not shown by ``repr``).
    """

    parameters: Mapping[str, Any]
    cron: str
    secret_name: str | None = None
    secret_value: str | None = field(default=None, repr=False)


def check_cron(cron: str) -> str:
    """``cron`` if Prefect accepts it as a cron schedule, else :class:`DeploymentError`."""
    from prefect.client.schemas.schedules import CronSchedule
    from pydantic import ValidationError

    try:
        CronSchedule(cron=cron)
    except (ValidationError, ValueError) as exc:
        raise DeploymentError(f"--cron {cron!r} is not a valid cron schedule "
                              "(five fields: minute hour day-of-month month day-of-week, e.g. '0 2 * * *')") from exc
    return cron


def plan_deployment(profile: str | Path, operations: str | Path, *, db: str | None = None,
                    out: str | Path | None = None, dask: str | None = None, cron: str = NIGHTLY_CRON,
                    label: str = "nightly", secret_name: str = DEFAULT_SECRET_BLOCK,
                    detection: DetectionSettings | None = None, measured_on: date | None = None) -> DeploymentPlan:
    """The deployment for these files and options (no server needed).

    Parameters
    ----------
    profile, operations : str or Path
        The measurement files as the worker sees them; relative paths are made absolute
        against the working directory (a process worker runs each flow run in a temporary folder).
    db : str, optional
        Store URL, checked as the store checks it (a supported database and driver); a SQLite
        file by a relative path is made absolute. With a password it goes into the Secret block
        ``secret_name``; without one, as the ``db_url`` parameter; ``None``: the worker's
        ``TRACKDEG_DB_URL`` (a run refuses a relative SQLite path there, where it would be lost).
    out : str or Path, optional
        Folder for the recordings (made absolute); default ``/recordings``.
    dask : str, optional
        Dask scheduler address; ``None``: the worker's ``TRACKDEG_DASK_ADDRESS``, else local.
    cron : str
        Schedule (cron syntax, UTC).
    label : str
        Stored with every run.
    secret_name : str
        Name of the Secret block for a URL with a password.
    detection : DetectionSettings, optional
        The detection settings of every run (default: the flow's defaults).
    measured_on : date, optional
        The campaign date every run records (else each profile's ``measured_on``).
    """
    if not secret_name.strip():
        raise DeploymentError("the Secret block name must not be empty")
    if db is not None:
        from trackdeg.errors import StoreURLError
        from trackdeg.store.engine import is_relative_sqlite_file, parse_url

        try:
            parsed = parse_url(db)  # the store's own check: a URL, a supported database and driver
        except StoreURLError as exc:
            raise DeploymentError(f"--db: {exc}") from None
        if is_relative_sqlite_file(parsed):
            # a process worker runs each flow run in a temporary folder: pin the file here
            db = parsed.set(database=str(Path(parsed.database or "").absolute())).render_as_string(hide_password=False)
    secret = db is not None and url_has_password(db)
    parameters = nightly_parameters(
        profile=str(Path(profile).absolute()), operations=str(Path(operations).absolute()),
        db_url=None if secret else db, db_url_secret=secret_name if secret else None,
        out_dir=None if out is None else str(Path(out).absolute()), dask_address=dask, label=label,
        **(detection.as_mapping() if detection is not None else {}),
        measured_on=None if measured_on is None else measured_on.isoformat())
    return DeploymentPlan(parameters=parameters, cron=check_cron(cron),
                          secret_name=secret_name if secret else None, secret_value=db if secret else None)


def nightly_deployment(plan: DeploymentPlan | None = None, *, work_pool_name: str | None = None,
                       **overrides: Any) -> Any:
    """The deployment as a Prefect ``RunnerDeployment`` (built without a server).

    ``plan`` gives its parameters and schedule; without one, :func:`nightly_parameters` of
    ``overrides`` and :data:`NIGHTLY_CRON`. The flow is referenced by module path."""
    from prefect.types.entrypoint import EntrypointType

    from trackdeg.orchestration.flow import rank_network

    if plan is None:
        plan = DeploymentPlan(parameters=nightly_parameters(**overrides), cron=NIGHTLY_CRON)
    elif overrides:
        raise TypeError("give either a plan or parameter overrides, not both")
    return rank_network.to_deployment(name=DEPLOYMENT_NAME, cron=plan.cron, parameters=dict(plan.parameters),
                                      tags=list(TAGS), description=DESCRIPTION, work_pool_name=work_pool_name,
                                      entrypoint_type=EntrypointType.MODULE_PATH)


def api_url() -> str | None:
    """The Prefect API this process talks to (``PREFECT_API_URL``), or ``None``."""
    from prefect.settings import PREFECT_API_URL

    value = PREFECT_API_URL.value()
    return str(value) if value else None


def require_api() -> str:
    """``PREFECT_API_URL``, checked to answer; :class:`DeploymentError` if unset or unreachable."""
    from prefect.client.orchestration import get_client

    url = api_url()
    if url is None:
        raise DeploymentError("PREFECT_API_URL is not set: point it at the Prefect server to register the "
                              "deployment on (started with 'prefect server start'), e.g. "
                              "PREFECT_API_URL=http://127.0.0.1:4200/api")
    with get_client(sync_client=True) as client:
        problem = client.api_healthcheck()
    if problem is not None:
        raise DeploymentError(f"the Prefect API at {url} does not answer: {problem}")
    return url


def ensure_work_pool(name: str = WORK_POOL) -> bool:
    """Create the process work pool ``name`` unless it exists; returns whether it was created.

    An existing process pool is left as it is; a pool of another type is a
    :class:`DeploymentError` (a process worker could not run its flow runs)."""
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.actions import WorkPoolCreate
    from prefect.exceptions import ObjectAlreadyExists, ObjectNotFound

    if not name.strip():
        raise DeploymentError("the work pool name must not be empty")
    with get_client(sync_client=True) as client:
        try:
            pool = client.read_work_pool(name)
        except ObjectNotFound:
            try:
                client.create_work_pool(WorkPoolCreate(name=name, type=WORK_POOL_TYPE))
                return True
            except ObjectAlreadyExists:  # created meanwhile by another deploy
                pool = client.read_work_pool(name)
    if pool.type != WORK_POOL_TYPE:
        raise DeploymentError(f"work pool {name!r} exists with type {pool.type!r}, not {WORK_POOL_TYPE!r}: "
                              "choose another --pool or delete that pool")
    return False


def save_secret(plan: DeploymentPlan) -> bool:
    """Save the plan's store URL into its Secret block (overwriting it); returns whether there
    was one to save."""
    if plan.secret_name is None or plan.secret_value is None:
        return False
    from prefect.blocks.system import Secret
    from pydantic import SecretStr

    Secret(value=SecretStr(plan.secret_value)).save(plan.secret_name, overwrite=True)
    return True


@dataclass(frozen=True)
class DeployOutcome:
    """What :func:`deploy` did.

    Attributes
    ----------
    deployment_id : str
        The deployment's id on the server (the same when registered again).
    pool : str
        The work pool it targets.
    pool_created : bool
        The pool did not exist and was created.
    secret_name : str or None
        The Secret block the store URL was saved into, if any.
    """

    deployment_id: str
    pool: str
    pool_created: bool
    secret_name: str | None


def deploy(plan: DeploymentPlan, pool: str = WORK_POOL) -> DeployOutcome:
    """Register ``plan`` as ``rank-network/nightly-network-ranking`` on the server at
    ``PREFECT_API_URL`` for the process work pool ``pool`` (created if missing). Idempotent."""
    import httpx
    from prefect.exceptions import PrefectException

    require_api()
    try:
        created = ensure_work_pool(pool)
        saved = save_secret(plan)
        deployment_id = nightly_deployment(plan, work_pool_name=pool).apply()
    except (PrefectException, httpx.HTTPError) as exc:  # the server refused, or went away
        raise DeploymentError(f"registering {DEPLOYMENT_NAME} on {api_url()} failed: {exc}") from exc
    return DeployOutcome(deployment_id=str(deployment_id), pool=pool, pool_created=created,
                         secret_name=plan.secret_name if saved else None)


def serve(plan: DeploymentPlan) -> None:
    """Serve ``plan`` from this process until interrupted (``flow.serve``: no work pool).

    Stopping it (Ctrl-C / SIGINT, or SIGTERM as ``docker stop`` and systemd send) pauses the
    deployment, so no scheduled run waits for a runner that is gone. Needs ``PREFECT_API_URL``
    like :func:`deploy`: Prefect's temporary local server runs no scheduler ("Cannot schedule
    flows on an ephemeral server"), so a nightly schedule would never fire."""
    import httpx
    from prefect.exceptions import PrefectException

    require_api()
    try:
        save_secret(plan)
    except (PrefectException, httpx.HTTPError) as exc:
        raise DeploymentError(f"saving the store URL's Secret block on {api_url()} failed: {exc}") from exc
    from prefect.types.entrypoint import EntrypointType

    from trackdeg.orchestration.flow import rank_network

    rank_network.serve(name=DEPLOYMENT_NAME, cron=plan.cron, parameters=dict(plan.parameters), tags=list(TAGS),
                       description=DESCRIPTION, entrypoint_type=EntrypointType.MODULE_PATH)
