"""The ``rank-network`` Prefect flow end to end (temporary local Prefect server, SQLite and
PostgreSQL stores), ``trackdeg run``, the artifact, the deployment and the compose file."""

from __future__ import annotations

import importlib.util
import json
import os
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

import pytest
import yaml
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.pipeline.orchestrator import evaluate_network
from trackdeg.pipeline.results import NetworkResult
from trackdeg.store import hotspots, runs
from trackdeg.testing.synthetic import write_network

# Prefect's default 20 s for the temporary server's first start (15-17 s idle) times out on a
# busy machine; read when prefect is first imported, which happens after collection.
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")

REPO = Path(__file__).resolve().parents[1]
SMALL_KM, SMALL_SEED = 1.0, 1  # 4 sections, 10 evaluations


def load_module(relative: str) -> ModuleType:
    """A module of ``flows/`` by path (the repository root is not on sys.path under pytest)."""
    path = REPO / relative
    spec = importlib.util.spec_from_file_location(f"_trackdeg_{path.stem}", path)
    assert spec is not None
    assert spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module", autouse=True)
def _stop_temporary_server() -> Iterator[None]:
    """Stop the temporary Prefect server after this module, while pytest still captures its
    log (at interpreter exit its "Stopping" line hits a closed stream)."""
    yield
    import time

    from prefect.server.api.server import SubprocessASGIServer

    from trackdeg.cli.run import EPHEMERAL_DRAIN_S

    time.sleep(EPHEMERAL_DRAIN_S)  # let it record the last task-run events
    for server in list(SubprocessASGIServer._instances.values()):
        server.stop()


@pytest.fixture(scope="module")
def network(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_network(tmp_path_factory.mktemp("flownet"), SMALL_KM, SMALL_SEED)


@pytest.fixture(scope="module")
def reference(network: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> NetworkResult:
    """The same network through the plain pipeline (no Prefect, no cache)."""
    base = tmp_path_factory.mktemp("ref")
    return evaluate_network(network["profile"], network["operations"], f"sqlite:///{base / 'ref.db'}",
                                     base / "out", recordings=False)


def flow_ranking(url: str, run_id: int) -> list[tuple[str, int, float]]:
    frame = hotspots(url, run=run_id)
    return list(zip(frame["hotspot_key"], frame["rank"].astype(int), frame["score_J_per_year"], strict=True))


def check_flow_run(network: dict[str, Path], reference: NetworkResult, url: str, out: Path) -> None:
    from trackdeg.orchestration.flow import rank_network

    result = rank_network(str(network["profile"]), str(network["operations"]), db_url=url, out_dir=str(out))
    assert result.run_key == reference.run_key
    assert result.n_evaluations == reference.n_evaluations == 10
    assert [(r["hotspot"], r["rank"]) for r in result.ranking] == [(r["hotspot"], r["rank"]) for r in reference.ranking]
    for mine, ref in zip(result.ranking, reference.ranking, strict=True):
        assert mine["score_J_per_year"] == pytest.approx(ref["score_J_per_year"], rel=1e-12)
    stored = flow_ranking(url, result.run_id)
    assert [k for k, _, _ in stored] == [r["hotspot"] for r in result.ranking]
    cli = CliRunner().invoke(app, ["hotspots", "--db", url, "--run", str(result.run_id), "--json"])
    assert cli.exit_code == 0, cli.output
    records = json.loads(cli.stdout)
    assert [(r["hotspot_key"], r["rank"]) for r in records] == [(k, rank) for k, rank, _ in stored]
    assert [r["score_J_per_year"] for r in records] == pytest.approx([s for _, _, s in stored], rel=1e-12)
    assert result.recordings is not None
    assert result.recordings.mcap.is_file()
    assert result.recordings.rrd.is_file()
    assert result.recordings.mcap.parent == out


def test_flow_into_sqlite(network: dict[str, Path], reference: NetworkResult, tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'flow.db'}"
    check_flow_run(network, reference, url, tmp_path / "out")
    assert len(runs(url)) == 1


def test_flow_into_postgresql(network: dict[str, Path], reference: NetworkResult, pg_url: str,
                              tmp_path: Path) -> None:
    check_flow_run(network, reference, pg_url, tmp_path / "out")


def test_flow_in_batches_gives_the_same_ranking(network: dict[str, Path], reference: NetworkResult,
                                               tmp_path: Path) -> None:
    from trackdeg.orchestration.flow import rank_network

    result = rank_network(str(network["profile"]), str(network["operations"]), db_url=f"sqlite:///{tmp_path / 'b.db'}",
                          out_dir=str(tmp_path / "out"), recordings=False, batch_size=4)
    assert result.n_evaluations == reference.n_evaluations
    assert [(r["hotspot"], r["rank"]) for r in result.ranking] == [(r["hotspot"], r["rank"]) for r in reference.ranking]
    assert [r["score_J_per_year"] for r in result.ranking] == pytest.approx(
        [r["score_J_per_year"] for r in reference.ranking], rel=1e-12)


def test_flow_publishes_the_ranking_artifact(network: dict[str, Path], tmp_path: Path) -> None:
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import ArtifactFilter, ArtifactFilterKey, FlowRunFilter, FlowRunFilterId

    from trackdeg.orchestration.flow import ARTIFACT_KEY, rank_network

    state = rank_network(str(network["profile"]), str(network["operations"]),
                         db_url=f"sqlite:///{tmp_path / 'a.db'}", out_dir=str(tmp_path / "out"), recordings=False,
                         return_state=True)
    result = state.result()
    with get_client(sync_client=True) as client:
        artifacts = client.read_artifacts(
            artifact_filter=ArtifactFilter(key=ArtifactFilterKey(any_=[ARTIFACT_KEY])),
            flow_run_filter=FlowRunFilter(id=FlowRunFilterId(any_=[state.state_details.flow_run_id])))
    assert len(artifacts) == 1
    markdown = artifacts[0].data
    assert artifacts[0].type == "markdown"
    assert f"Hotspot ranking, run {result.run_id}" in markdown
    for row in result.ranking:
        assert f"`{row['hotspot']}`" in markdown
    assert "## Per line" in markdown
    assert "| L001 |" in markdown


def test_cli_run_prints_the_top_hotspots_and_recordings(network: dict[str, Path], tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    out = CliRunner().invoke(app, ["run", str(network["profile"]), str(network["operations"]), "--db", url,
                                   "--out", str(tmp_path / "rec")])
    assert out.exit_code == 0, out.output
    frame = hotspots(url)
    assert frame["hotspot_key"].iloc[0].split("/")[0] in out.stdout
    assert f"mcap: {tmp_path / 'rec'}/run-" in out.stdout
    assert ".rrd" in out.stdout


def test_cli_run_bad_input_exits_2_and_touches_nothing(network: dict[str, Path], tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    first = CliRunner().invoke(app, ["run", str(network["profile"]), str(network["operations"]), "--db", url,
                                     "--out", str(tmp_path / "rec"), "--no-prefect", "--jobs", "1"])
    assert first.exit_code == 0, first.output
    bad_ops = tmp_path / "ops.csv"
    text = Path(network["operations"]).read_text().splitlines()
    bad_ops.write_text("\n".join([text[0], text[1].replace("80.0", "-80.0", 1), *text[2:]]) + "\n")
    before_db = (tmp_path / "cli.db").read_bytes()
    before_out = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "rec").iterdir()}
    bad = CliRunner().invoke(app, ["run", str(network["profile"]), str(bad_ops), "--db", url,
                                   "--out", str(tmp_path / "rec")])
    assert bad.exit_code == 2, bad.output
    assert "ops.csv, row 2, column 'speed_kmh'" in bad.stderr
    assert (tmp_path / "cli.db").read_bytes() == before_db
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "rec").iterdir()} == before_out
    assert not list(tmp_path.glob(".rec.staging-*"))


def test_store_task_retries_with_back_off_and_evaluate_is_cached() -> None:
    from trackdeg.orchestration.flow import evaluate_task, evaluation_task_cache_key, store_task

    assert store_task.retries == 3
    assert store_task.retry_delay_seconds == [1, 2, 4]
    assert evaluate_task.cache_key_fn is evaluation_task_cache_key
    assert evaluate_task.persist_result is True


def test_nightly_deployment_schedule_and_parameters() -> None:
    deploy = load_module("flows/deploy.py")
    dep = deploy.nightly_deployment(profile="/data/x/profile.csv", db_url="postgresql+psycopg://u@h/db")
    assert dep.name == "nightly-network-ranking"
    assert dep.flow_name == "rank-network"
    assert len(dep.schedules) == 1
    assert dep.schedules[0].schedule.cron == "0 2 * * *"
    assert dep.parameters == {"profile": "/data/x/profile.csv", "operations": "/data/network/operations.csv",
                              "db_url": "postgresql+psycopg://u@h/db", "out_dir": "/recordings",
                              "dask_address": None, "label": "nightly"}
    # every parameter is one the flow accepts
    from trackdeg.orchestration.flow import rank_network

    assert set(dep.parameters) <= set(rank_network.parameters.properties)
    with pytest.raises(TypeError, match="unknown flow parameter"):
        deploy.nightly_deployment(profil="typo.csv")
    entry = load_module("flows/rank_network.py")
    assert entry.rank_network is rank_network


def test_compose_file_services_images_ports_environment() -> None:
    compose = yaml.safe_load((REPO / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"postgres", "prefect-server", "worker", "dask-scheduler", "dask-worker"} <= set(services)
    assert services["postgres"]["image"].startswith("postgres:")
    assert services["prefect-server"]["image"].startswith("prefecthq/prefect:3")
    assert "4200:4200" in services["prefect-server"]["ports"]
    assert "8786:8786" in services["dask-scheduler"]["ports"]
    server_env = services["prefect-server"]["environment"]
    assert server_env["PREFECT_API_DATABASE_CONNECTION_URL"].startswith("postgresql+asyncpg://")
    assert server_env["PREFECT_API_DATABASE_CONNECTION_URL"].endswith("@postgres:5432/prefect")
    worker = services["worker"]
    assert "--type" in worker["command"]
    assert "process" in worker["command"]
    env = worker["environment"]
    assert env["PREFECT_API_URL"] == "http://prefect-server:4200/api"
    assert env["TRACKDEG_DB_URL"].startswith("postgresql+psycopg://")
    assert env["TRACKDEG_DASK_ADDRESS"] == "tcp://dask-scheduler:8786"
    assert env["PREFECT_SERVER_ANALYTICS_ENABLED"] == "false"
    assert any(v.endswith(":/data/network:ro") for v in worker["volumes"])
    assert "recordings:/recordings" in worker["volumes"]
    assert services["dask-worker"]["image"] == worker["image"] == services["dask-scheduler"]["image"]
    assert services["dask-worker"]["environment"]["PREFECT_API_URL"] == env["PREFECT_API_URL"]
    from trackdeg.pipeline.executors import malloc_environment

    assert malloc_environment().items() <= services["dask-worker"]["environment"].items()
    assert {"pgdata", "recordings"} <= set(compose["volumes"])
    init_sql = (REPO / "docker" / "initdb" / "01-databases.sql").read_text()
    assert "CREATE DATABASE prefect" in init_sql
