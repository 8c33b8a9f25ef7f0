"""The nightly service end to end, as it runs in production, on this one machine.

Real processes, each started here and stopped by PID at the end, pass or fail:

- ``prefect server start`` on PostgreSQL (its own database, created here), 127.0.0.1, free port;
- ``dask scheduler`` and two ``dask worker`` processes (the ``distributed`` CLI, no LocalCluster),
  the workers reporting to that server (``PREFECT_API_URL``);
- ``trackdeg deploy`` (twice: idempotent) against that server, with a store URL that carries a
  password (a role created here; the password must end up in a Secret block, in no parameter);
- ``prefect worker start --pool ...`` that picks up a run triggered with ``prefect deployment run``.

The run solves on the Dask cluster, writes into a fresh PostgreSQL store and into an ``--out``
that is its own file system (a tmpfs mounted here as root, as in CI; elsewhere a folder on
/dev/shm, and the check that nothing is staged outside ``--out`` is made explicitly).
Then the worker is SIGKILLed (with its flow-run process) in the middle of a second network's
solves; a new worker re-runs it: the finished solves come from the cache and the store holds the
run once.

Skipped (with the PostgreSQL tests' reason) only where ``TRACKDEG_TEST_PG_URL`` is unset.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

import processes
from processes import Processes, Started, free_port, process_environment

#: The end-to-end tests: they start the whole service (and need PostgreSQL).
service = pytest.mark.service

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"
BIN = Path(sys.executable).parent
DEPLOYMENT = "rank-network/nightly-network-ranking"
#: The second network, killed part-way: 2 km synthetic, one Prefect task per solve.
CRASH_KM, CRASH_SEED = 2.0, 5
#: Kill the worker once this many solves of the second network are finished.
KILL_AFTER_SOLVES = 4
TERMINAL = {"COMPLETED", "FAILED", "CRASHED", "CANCELLED"}


def wait_for(what: str, check: Callable[[], Any], timeout: float, services: Processes, interval: float = 0.25) -> Any:
    """:func:`processes.wait_for` with the service's vital processes: the Prefect server and the
    Dask cluster (a Prefect worker may exit: it is killed on purpose)."""
    return processes.wait_for(what, check, services, timeout, interval=interval, vital=("prefect-server", "dask"))


# --------------------------------------------------------------------------------------
# PostgreSQL: a role with a password, the Prefect server's database and the store
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Databases:
    prefect_url: str  # asyncpg, for the Prefect server
    store_url: str  # psycopg, with the role's password
    password: str
    admin_url: str


@contextlib.contextmanager
def databases(admin_url: str) -> Iterator[Databases]:
    import sqlalchemy as sa

    tag = uuid.uuid4().hex[:10]
    role, password = f"trackdeg_svc_{tag}", f"pw-{uuid.uuid4().hex}"
    prefect_db, store_db = f"trackdeg_svc_prefect_{tag}", f"trackdeg_svc_store_{tag}"
    admin = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT")
    base = sa.make_url(admin_url)
    try:
        with admin.connect() as conn:
            conn.execute(sa.text(f"CREATE ROLE \"{role}\" LOGIN PASSWORD '{password}'"))
            conn.execute(sa.text(f'CREATE DATABASE "{prefect_db}"'))
            conn.execute(sa.text(f'CREATE DATABASE "{store_db}" OWNER "{role}"'))
        yield Databases(
            prefect_url=base.set(drivername="postgresql+asyncpg", database=prefect_db).render_as_string(
                hide_password=False),
            store_url=base.set(username=role, password=password, database=store_db).render_as_string(
                hide_password=False),
            password=password, admin_url=admin_url)
    finally:
        with admin.connect() as conn:
            for name in (prefect_db, store_db):
                conn.execute(sa.text("SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                                     "WHERE datname = :n AND pid <> pg_backend_pid()"), {"n": name})
                conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
            conn.execute(sa.text(f'DROP ROLE IF EXISTS "{role}"'))
        admin.dispose()


# --------------------------------------------------------------------------------------
# --out on its own file system
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def separate_filesystem(parent: Path) -> Iterator[tuple[Path, bool]]:
    """``(folder, mounted)``: a tmpfs mounted on ``parent/out`` where this process may mount
    (root, as in CI), else a fresh folder on /dev/shm (``mounted`` False)."""
    out = parent / "out"
    out.mkdir(parents=True)
    mounted = False
    if os.geteuid() == 0 and shutil.which("mount"):
        mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256m", "tmpfs", str(out)],
                                 capture_output=True, check=False).returncode == 0
    if not mounted:
        out = Path(f"/dev/shm/trackdeg-svc-{uuid.uuid4().hex[:10]}") / "out"
        out.mkdir(parents=True)
    try:
        yield out, mounted
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(out)], check=False)
        else:
            shutil.rmtree(out.parent, ignore_errors=True)


# --------------------------------------------------------------------------------------
# The Prefect REST API (plain HTTP: this test process does not import Prefect)
# --------------------------------------------------------------------------------------
class Api:
    def __init__(self, url: str) -> None:
        import httpx

        self.url = url
        self.http = httpx.Client(base_url=url, timeout=30)

    def close(self) -> None:
        self.http.close()

    def get(self, path: str) -> Any:
        response = self.http.get(path)
        response.raise_for_status()
        return response.json()

    def post(self, path: str, body: Mapping[str, Any]) -> Any:
        response = self.http.post(path, json=dict(body))
        response.raise_for_status()
        return response.json()

    def flow_run(self, run_id: str) -> dict[str, Any]:
        return dict(self.get(f"/flow_runs/{run_id}"))

    def state(self, run_id: str) -> str | None:
        state = self.flow_run(run_id).get("state")
        return None if state is None else str(state["type"])

    def task_runs(self, flow_run_id: str) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = []
        while True:
            page = self.post("/task_runs/filter", {"flow_runs": {"id": {"any_": [flow_run_id]}},
                                                    "limit": 200, "offset": len(out)})
            out += page
            if len(page) < 200:
                return out


def evaluate_runs(api: Api, flow_run_id: str) -> list[dict[str, Any]]:
    """The flow run's task runs of the solve tasks (``evaluate`` / ``evaluate-batch``)."""
    return [t for t in api.task_runs(flow_run_id) if str(t["name"]).startswith("evaluate")]


def finished(tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [t for t in tasks if t.get("state_type") == "COMPLETED"]


# --------------------------------------------------------------------------------------
# The topology
# --------------------------------------------------------------------------------------
@dataclass
class Topology:
    services: Processes
    api: Api
    env: dict[str, str]  # for clients of the server (trackdeg deploy, prefect CLI, workers)
    scheduler: str
    pool: str
    db: Databases
    out: Path
    out_mounted: bool
    cache: Path
    tmp: Path

    def cli(self, *argv: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
        return subprocess.run(list(argv), env=self.env, capture_output=True, text=True, timeout=timeout,
                              cwd=self.tmp, check=False)

    def start_worker(self, name: str) -> Started:
        """``prefect worker start --pool ... --with-healthcheck``, polling every second; returns
        once its /health answers (what docker-compose's healthcheck of the worker asks)."""
        port = free_port()
        env = {**self.env, "PREFECT_HOME": str(self.tmp / f"home-{name}"), "PREFECT_WORKER_QUERY_SECONDS": "1",
               "PREFECT_WORKER_WEBSERVER_HOST": "127.0.0.1", "PREFECT_WORKER_WEBSERVER_PORT": str(port)}
        started = self.services.start(name, [str(BIN / "prefect"), "worker", "start", "--pool", self.pool,
                                             "--type", "process", "--name", name, "--with-healthcheck"], env)
        wait_for(f"{name}'s /health", lambda: self.api.http.get(f"http://127.0.0.1:{port}/health").is_success,
                 120, self.services)
        return started

    def trigger(self, *params: str) -> str:
        """``prefect deployment run`` (with ``--param k=v``); the new flow run's id."""
        argv = [str(BIN / "prefect"), "deployment", "run", DEPLOYMENT]
        for p in params:
            argv += ["--param", p]
        done = self.cli(*argv)
        assert done.returncode == 0, done.stdout + done.stderr
        found = re.search(r"UUID:\s*([0-9a-f-]{36})", done.stdout)
        assert found is not None, done.stdout
        return found.group(1)

    def trigger_api(self, **parameters: Any) -> str:
        """A run of the deployment created through the REST API (what ``prefect deployment run``
        calls; no CLI start-up), with these parameters over the deployment's; its id."""
        deployment = self.api.get(f"/deployments/name/{DEPLOYMENT}")
        return str(self.api.post(f"/deployments/{deployment['id']}/create_flow_run", {"parameters": parameters})["id"])

    def wait_terminal(self, run_id: str, timeout: float) -> str:
        state = wait_for(f"flow run {run_id} to finish", lambda: (s := self.api.state(run_id)) in TERMINAL and s,
                         timeout, self.services, interval=0.5)
        return str(state)


def base_env(tmp: Path) -> dict[str, str]:
    return process_environment(tmp / "home-client")


@pytest.fixture(scope="module")
def topology(pg_admin_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Topology]:
    """The whole service, started once for this module; every process stopped by PID at the end."""
    tmp = tmp_path_factory.mktemp("service")
    services = Processes(tmp / "logs")
    with contextlib.ExitStack() as stack:
        db = stack.enter_context(databases(pg_admin_url))
        out, mounted = stack.enter_context(separate_filesystem(tmp / "outfs"))
        stack.callback(services.stop_all)  # first on the way out: before the databases are dropped
        env = base_env(tmp)
        api_port, sched_port, dash_port = free_port(), free_port(), free_port()
        api_url = f"http://127.0.0.1:{api_port}/api"
        services.start("prefect-server", [str(BIN / "prefect"), "server", "start", "--host", "127.0.0.1",
                                          "--port", str(api_port)],
                       {**env, "PREFECT_HOME": str(tmp / "home-server"), "PREFECT_UI_ENABLED": "false",
                        "PREFECT_SERVER_DATABASE_CONNECTION_URL": db.prefect_url})
        scheduler = f"tcp://127.0.0.1:{sched_port}"
        services.start("dask-scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                                          str(sched_port), "--dashboard-address", f"127.0.0.1:{dash_port}"], env)
        cache = tmp / "task-cache"
        env.update({"PREFECT_API_URL": api_url, "PREFECT_LOCAL_STORAGE_PATH": str(cache)})
        from trackdeg.pipeline.executors import malloc_environment

        worker_ports = [free_port(), free_port()]
        for k, port in enumerate(worker_ports, start=1):
            services.start(f"dask-worker-{k}", [str(BIN / "dask"), "worker", scheduler, "--nworkers", "1",
                                                "--nthreads", "1", "--host", "127.0.0.1", "--name", f"w{k}",
                                                "--dashboard-address", f"127.0.0.1:{port}"],
                           {**env, **malloc_environment(), "PREFECT_HOME": str(tmp / f"home-dask-{k}")})
        api = stack.enter_context(contextlib.closing(Api(api_url)))
        wait_for("the Prefect server's /health", lambda: api.get("/health") is True, 120, services)
        # the scheduler's HTTP /health: what docker-compose's healthcheck of dask-scheduler asks
        wait_for("the Dask scheduler's /health",
                 lambda: api.http.get(f"http://127.0.0.1:{dash_port}/health").text == "ok", 60, services)
        for port in worker_ports:  # a Dask worker's HTTP /health, as docker-compose asks it
            wait_for(f"the Dask worker's /health on {port}",
                     lambda port=port: api.http.get(f"http://127.0.0.1:{port}/health").text == "ok", 90, services)
        assert dask_workers(scheduler) == 2
        yield Topology(services=services, api=api, env=env, scheduler=scheduler,
                       pool=f"trackdeg-test-{uuid.uuid4().hex[:6]}", db=db, out=out, out_mounted=mounted,
                       cache=cache, tmp=tmp)


def dask_workers(scheduler: str) -> int:
    from distributed import Client

    with Client(scheduler, timeout=10) as client:
        return len(client.scheduler_info(n_workers=-1)["workers"])


def dask_executed(scheduler: str) -> int:
    """Tasks the cluster's workers have executed so far."""
    from distributed import Client

    with Client(scheduler, timeout=10) as client:
        counts = client.run(lambda dask_worker: dask_worker.state.executed_count)
    return sum(counts.values())


def store_runs(url: str) -> list[tuple[str, str, str | None]]:
    import sqlalchemy as sa

    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            return [tuple(r) for r in conn.execute(sa.text("SELECT run_key, status, label FROM runs ORDER BY id"))]
    finally:
        engine.dispose()


def ranking(url: str, run_id: int | None = None) -> list[tuple[str, int, float]]:
    from trackdeg.store import hotspots

    frame = hotspots(url, run=run_id)
    return list(zip(frame["hotspot_key"], frame["rank"].astype(int), frame["score_J_per_year"], strict=True))


# --------------------------------------------------------------------------------------
# The deployment without a server
# --------------------------------------------------------------------------------------
def test_plan_puts_a_password_into_a_secret_block_and_never_into_the_parameters(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from trackdeg.orchestration.deployment import DEFAULT_SECRET_BLOCK, nightly_deployment, plan_deployment

    monkeypatch.chdir(tmp_path)
    secret_url = "postgresql+psycopg://trackdeg:s3cret-pw@db:5432/trackdeg_store"
    plan = plan_deployment("net/profile.csv", "net/operations.csv", db=secret_url, out="rec",
                           dask="tcp://sched:8786", cron="30 1 * * *", label="tonight")
    assert plan.parameters == {"profile": str(tmp_path / "net" / "profile.csv"),
                               "operations": str(tmp_path / "net" / "operations.csv"), "db_url": None,
                               "db_url_secret": DEFAULT_SECRET_BLOCK, "out_dir": str(tmp_path / "rec"),
                               "dask_address": "tcp://sched:8786", "label": "tonight"}
    assert (plan.secret_name, plan.secret_value) == (DEFAULT_SECRET_BLOCK, secret_url)
    assert "s3cret-pw" not in repr(plan)
    dep = nightly_deployment(plan, work_pool_name="pool-x")
    assert dep.name == "nightly-network-ranking"
    assert dep.flow_name == "rank-network"
    assert dep.entrypoint == "trackdeg.orchestration.flow.rank_network"
    assert dep.work_pool_name == "pool-x"
    assert [s.schedule.cron for s in dep.schedules] == ["30 1 * * *"]
    assert dep.parameters == dict(plan.parameters)
    assert "s3cret-pw" not in json.dumps(dep.parameters)
    from trackdeg.orchestration.flow import rank_network

    assert set(dep.parameters) <= set(rank_network.parameters.properties)
    # a password in the query counts too
    assert plan_deployment("p", "o", db="postgresql+psycopg://u@h/db?password=x").secret_name == DEFAULT_SECRET_BLOCK
    # without a password the URL goes as it is; without --db, neither (the worker's TRACKDEG_DB_URL)
    plain = plan_deployment("/p.csv", "/o.csv", db="sqlite:////srv/store.db", secret_name="other")
    assert plain.parameters["db_url"] == "sqlite:////srv/store.db"
    assert "db_url_secret" not in plain.parameters
    assert plain.secret_name is None
    bare = plan_deployment("/p.csv", "/o.csv")
    assert bare.parameters["db_url"] is None
    assert bare.parameters["out_dir"] == "/recordings"
    assert bare.cron == "0 2 * * *"


def test_deployment_refuses_what_would_leak_or_fail(monkeypatch: pytest.MonkeyPatch) -> None:
    from trackdeg.errors import DeploymentError
    from trackdeg.orchestration.deployment import nightly_deployment, nightly_parameters, plan_deployment

    with pytest.raises(DeploymentError, match="carries a password") as err:
        nightly_parameters(db_url="postgresql+psycopg://u:hunter2@h/db")
    assert "hunter2" not in str(err.value)
    with pytest.raises(TypeError, match="unknown flow parameter"):
        nightly_deployment(profil="typo.csv")
    with pytest.raises(DeploymentError, match="not a valid cron schedule"):
        plan_deployment("/p", "/o", cron="every night")
    with pytest.raises(DeploymentError, match="not a valid URL"):
        plan_deployment("/p", "/o", db="no url at all")
    # checked as the store checks it: a driver or database the store cannot use fails at deploy
    # time, not every night on the worker
    with pytest.raises(DeploymentError, match="unsupported driver 'asyncpg'"):
        plan_deployment("/p", "/o", db="postgresql+asyncpg://u@h/db")
    with pytest.raises(DeploymentError, match="unsupported database 'mysql'"):
        plan_deployment("/p", "/o", db="mysql://u@h/x")


def test_a_deployment_never_writes_its_store_into_the_workers_temporary_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A process worker runs each flow run in a temporary folder: a relative SQLite path is made
    absolute at deploy time, and a deployment's run refuses one that reaches it otherwise (the
    worker's TRACKDEG_DB_URL, or the default sqlite:///trackdeg.db)."""
    from trackdeg.errors import FlowParameterError
    from trackdeg.orchestration.deployment import plan_deployment
    from trackdeg.orchestration.flow import refuse_relative_sqlite

    monkeypatch.chdir(tmp_path)
    plan = plan_deployment("/p.csv", "/o.csv", db="sqlite:///stores/nightly.db")
    assert plan.parameters["db_url"] == f"sqlite:///{tmp_path / 'stores' / 'nightly.db'}"
    monkeypatch.delenv("TRACKDEG_DB_URL", raising=False)
    with pytest.raises(FlowParameterError, match="relative path"):
        refuse_relative_sqlite(None)  # the default store
    with pytest.raises(FlowParameterError, match="relative path"):
        refuse_relative_sqlite("sqlite:///x.db")
    monkeypatch.setenv("TRACKDEG_DB_URL", f"sqlite:///{tmp_path / 'abs.db'}")
    refuse_relative_sqlite(None)
    refuse_relative_sqlite("postgresql+psycopg://postgres@127.0.0.1/test")


def test_cli_deploy_without_prefect_api_url_exits_2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from typer.testing import CliRunner

    from trackdeg.cli import app

    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    result = CliRunner().invoke(app, ["deploy", "--db", "postgresql+psycopg://u:pw-123@h/db",
                                      str(SAMPLE / "profile.csv"), str(SAMPLE / "operations.csv")])
    assert result.exit_code == 2, result.output
    assert "PREFECT_API_URL is not set" in result.stderr
    assert "Traceback" not in result.output
    assert "pw-123" not in result.output
    serve = CliRunner().invoke(app, ["serve", str(SAMPLE / "profile.csv"), str(SAMPLE / "operations.csv")])
    assert serve.exit_code == 2, serve.output
    assert "PREFECT_API_URL is not set" in serve.stderr
    bad = CliRunner().invoke(app, ["deploy", "--cron", "99 * * * *", str(SAMPLE / "profile.csv"),
                                   str(SAMPLE / "operations.csv")])
    assert bad.exit_code == 2
    assert "--cron '99 * * * *' is not a valid cron schedule" in bad.stderr


# --------------------------------------------------------------------------------------
# The service end to end
# --------------------------------------------------------------------------------------
@service
@pytest.mark.postgres
def test_deploy_then_a_worker_runs_it_on_dask_into_postgresql_and_a_separate_filesystem(
        topology: Topology, tmp_path: Path) -> None:
    t = topology
    t0 = time.monotonic()
    trackdeg = str(BIN / "trackdeg")
    deploy_argv = [trackdeg, "deploy", "--db", t.db.store_url, "--out", str(t.out), "--dask", t.scheduler,
                   "--pool", t.pool, "--label", "service-test", str(SAMPLE / "profile.csv"),
                   str(SAMPLE / "operations.csv")]
    # the reference, meanwhile: the same inputs through `trackdeg run --no-prefect`, into SQLite
    ref_url = f"sqlite:///{tmp_path / 'ref.db'}"
    ref = t.services.start("reference-run", [trackdeg, "run", "--no-prefect", "--db", ref_url, "--out",
                                             str(tmp_path / "ref-out"), str(SAMPLE / "profile.csv"),
                                             str(SAMPLE / "operations.csv")], base_env(tmp_path))
    first = t.cli(*deploy_argv)
    assert first.returncode == 0, first.stdout + first.stderr
    assert f"work pool {t.pool!r} (created)" in first.stdout
    assert t.db.password not in first.stdout + first.stderr
    again = t.cli(*deploy_argv)  # idempotent: same deployment, the pool kept, no error
    assert again.returncode == 0, again.stdout + again.stderr
    assert "(created)" not in again.stdout
    deployment = t.api.get(f"/deployments/name/{DEPLOYMENT}")
    assert deployment["id"] in first.stdout
    assert deployment["id"] in again.stdout
    assert deployment["work_pool_name"] == t.pool
    assert t.api.get(f"/work_pools/{t.pool}")["type"] == "process"
    assert [s["schedule"]["cron"] for s in deployment["schedules"]] == ["0 2 * * *"]
    assert deployment["entrypoint"] == "trackdeg.orchestration.flow.rank_network"
    params = deployment["parameters"]
    assert params["db_url_secret"] == "trackdeg-store-url"
    assert params.get("db_url") is None
    assert params["out_dir"] == str(t.out)
    assert params["dask_address"] == t.scheduler
    assert t.db.password not in json.dumps(deployment)

    t.start_worker("worker-1")
    executed_before = dask_executed(t.scheduler)
    run_id = t.trigger()
    state = t.wait_terminal(run_id, 240)
    assert state == "COMPLETED", t.services.tail()
    assert dask_executed(t.scheduler) > executed_before  # the solves ran on the Dask workers
    assert ref.proc.wait(timeout=300) == 0, t.services.tail("reference-run")

    # the store: one complete run, ranked as the plain pipeline ranks it
    stored = store_runs(t.db.store_url)
    assert [(status, label) for _, status, label in stored] == [("complete", "service-test")]
    mine, reference = ranking(t.db.store_url), ranking(ref_url)
    assert [(k, r) for k, r, _ in mine] == [(k, r) for k, r, _ in reference]
    assert [s for _, _, s in mine] == pytest.approx([s for _, _, s in reference], rel=1e-12)
    assert len(mine) > 0

    # the recordings, on the other file system, published whole, nothing staged beside --out
    if t.out_mounted:
        assert t.out.stat().st_dev != t.out.parent.stat().st_dev
    files = sorted(p for p in t.out.rglob("*") if p.is_file())
    assert [p.suffix for p in files] == [".mcap", ".rrd"], files
    assert all(p.parent == t.out for p in files)
    assert files[0].stem == files[1].stem
    assert not [p for p in t.out.parent.iterdir() if p != t.out], "staging left beside --out"
    verify = subprocess.run([str(BIN / "rerun"), "rrd", "verify", str(files[1])], capture_output=True, text=True,
                            timeout=120, check=False, env=base_env(tmp_path))
    assert verify.returncode == 0, verify.stdout + verify.stderr
    from mcap.reader import make_reader

    with files[0].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    assert summary.statistics is not None
    assert summary.statistics.message_count > 0
    assert len(summary.channels) > 0

    # the artifact
    artifacts = t.api.post("/artifacts/filter", {"artifacts": {"key": {"any_": ["hotspot-ranking"]}},
                                                 "flow_runs": {"id": {"any_": [run_id]}}})
    assert len(artifacts) == 1
    assert artifacts[0]["type"] == "markdown"
    assert "# Hotspot ranking, run" in artifacts[0]["data"]
    assert f"`{mine[0][0]}`" in artifacts[0]["data"]

    # the password: in no flow run's parameters, through the API and in the server's database
    flow_run = t.api.flow_run(run_id)
    assert flow_run["parameters"]["db_url_secret"] == "trackdeg-store-url"
    assert t.db.password not in json.dumps(flow_run)
    import sqlalchemy as sa

    server_db = sa.make_url(t.db.prefect_url).set(drivername="postgresql+psycopg")
    engine = sa.create_engine(server_db)
    try:
        with engine.connect() as conn:
            texts = [r[0] for r in conn.execute(sa.text("SELECT parameters::text FROM flow_run "
                                                        "UNION ALL SELECT parameters::text FROM deployment"))]
    finally:
        engine.dispose()
    assert texts
    assert not [x for x in texts if t.db.password in x]
    print(f"\nservice run: {time.monotonic() - t0:.1f} s from deploy to checked", flush=True)


@service
@pytest.mark.postgres
def test_worker_killed_mid_run_then_rerun_reuses_finished_solves_and_stores_once(topology: Topology) -> None:
    from trackdeg.testing.synthetic import write_network

    t = topology
    t0 = time.monotonic()
    net = write_network(t.tmp / "crash-net", CRASH_KM, CRASH_SEED)
    params = {"profile": str(net["profile"]), "operations": str(net["operations"]), "label": "crash-rerun",
              "batch_size": 1, "recordings": False}
    runs_before = store_runs(t.db.store_url)
    cached_before = {p.name for p in t.cache.iterdir()} if t.cache.is_dir() else set()
    victim = next((s for s in t.services.started if s.name == "worker-1" and s.proc.poll() is None), None)
    if victim is None:
        victim = t.start_worker("worker-1b")
    doomed = t.trigger_api(**params)

    def persisted() -> set[str]:
        """The solves of this network finished so far: their results, persisted by the Dask
        workers into the shared result storage (seen at once, unlike the API's task states)."""
        return {p.name for p in t.cache.iterdir()} - cached_before if t.cache.is_dir() else set()

    def partly_solved() -> bool:
        assert t.api.state(doomed) not in TERMINAL, "the run finished before it could be killed"
        return len(persisted()) >= KILL_AFTER_SOLVES

    wait_for("the first solves of the second network", partly_solved, 300, t.services, interval=0.1)
    t.services.kill(victim)  # SIGKILL: the worker and its flow-run process, mid-solve
    time.sleep(3)  # a solve a Dask worker was running when its client vanished finishes and persists
    solved_before = persisted()
    killed = evaluate_runs(t.api, doomed)
    assert t.api.state(doomed) in {"RUNNING", "CRASHED"}  # nobody is left to finish it
    assert store_runs(t.db.store_url) == runs_before  # killed before its store write
    assert len(solved_before) >= KILL_AFTER_SOLVES

    rerun = t.trigger_api(**params)  # waits for a worker
    t.start_worker("worker-2")
    assert t.wait_terminal(rerun, 300) == "COMPLETED", t.services.tail()
    tasks = evaluate_runs(t.api, rerun)
    cached = [x for x in tasks if x.get("state_name") == "Cached"]
    assert len(tasks) > len(solved_before), "the killed run had already solved everything"
    assert len(finished(killed)) < len(tasks)  # the kill came mid-solve
    # every solve persisted before the kill is reused, not solved again; the rest is solved now
    assert len(cached) >= len(solved_before), (len(cached), len(solved_before))
    assert len(cached) < len(tasks)
    assert len(persisted()) == len(tasks)
    after = store_runs(t.db.store_url)
    assert after[:len(runs_before)] == runs_before
    assert [(status, label) for _, status, label in after[len(runs_before):]] == [("complete", "crash-rerun")]
    assert len({key for key, _, _ in after}) == len(after)
    print(f"\nservice crash and re-run: {time.monotonic() - t0:.1f} s "
          f"({len(solved_before)} of {len(tasks)} solves finished before the kill)", flush=True)


@service
@pytest.mark.postgres
def test_serve_registers_the_deployment_in_process_and_pauses_it_when_stopped(topology: Topology) -> None:
    t = topology
    argv = [str(BIN / "trackdeg"), "serve", "--db", t.db.store_url, "--out", str(t.out), "--cron", "15 3 * * *",
            str(SAMPLE / "profile.csv"), str(SAMPLE / "operations.csv")]
    served = t.services.start("serve", argv, {**t.env, "PREFECT_HOME": str(t.tmp / "home-serve")})

    def serving() -> dict[str, Any] | None:
        dep = dict(t.api.get(f"/deployments/name/{DEPLOYMENT}"))
        crons = [s["schedule"]["cron"] for s in dep["schedules"]]
        return dep if crons == ["15 3 * * *"] and dep["work_pool_name"] is None and not dep["paused"] else None

    dep = wait_for("trackdeg serve to register the deployment", serving, 120, t.services, interval=0.5)
    assert dep["parameters"]["db_url_secret"] == "trackdeg-store-url"
    assert t.db.password not in json.dumps(dep)
    # the runner polls for its runs once it has started: then a stop pauses the deployment
    wait_for("trackdeg serve to start serving", lambda: "is being served" in served.log.read_text(), 60, t.services)
    seen = datetime.now(UTC)
    wait_for("trackdeg serve to poll", lambda: datetime.fromisoformat(
        t.api.get(f"/deployments/name/{DEPLOYMENT}")["last_polled"]) > seen, 60, t.services, interval=0.5)
    served.proc.send_signal(signal.SIGTERM)  # docker stop, systemd
    assert served.proc.wait(timeout=60) == 0, t.services.tail("serve")
    assert t.api.get(f"/deployments/name/{DEPLOYMENT}")["paused"] is True
