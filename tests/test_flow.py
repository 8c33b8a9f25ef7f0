"""The ``rank-network`` Prefect flow end to end (temporary local Prefect server, SQLite and
PostgreSQL stores), ``trackdeg run`` (its console: quiet, ``--verbose``, one message per expected
error, literal line ids), the artifact, and the store's password, which is never a flow parameter.
(The deployment and the compose file: ``tests/test_compose.py``, ``tests/test_service.py``.)"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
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
    assert not list((tmp_path / "rec").glob(".staging-*"))


def test_store_task_retries_with_back_off_and_evaluate_is_cached() -> None:
    from trackdeg.orchestration.flow import (
        evaluate_batch_task,
        evaluate_task,
        evaluation_batch_cache_key,
        evaluation_task_cache_key,
        store_task,
    )

    assert store_task.retries == 3
    assert store_task.retry_delay_seconds == [1, 2, 4]
    assert evaluate_task.cache_key_fn is evaluation_task_cache_key
    assert evaluate_task.persist_result is True
    assert evaluate_batch_task.cache_key_fn is evaluation_batch_cache_key
    assert evaluate_batch_task.persist_result is True


def test_solves_are_batched_at_every_size() -> None:
    from trackdeg.orchestration.flow import MAX_BATCH_SIZE, MIN_BATCH_SIZE, auto_batch_size

    assert auto_batch_size(10) == MIN_BATCH_SIZE  # 2 tasks, not 10
    assert auto_batch_size(181) == 46  # 20 km: 4 tasks
    assert auto_batch_size(965) == MAX_BATCH_SIZE == 200  # 100 km: 5 tasks
    assert auto_batch_size(9432) == MAX_BATCH_SIZE  # 1,000 km: 48 tasks
    for n in (1, 10, 30, 181, 400, 401, 965, 9432):
        b = auto_batch_size(n)
        assert MIN_BATCH_SIZE <= b <= MAX_BATCH_SIZE
        assert -(-n // b) <= 4 or b == MAX_BATCH_SIZE  # never more than 2 tasks per worker below the cap


# --------------------------------------------------------------------------------------
# The console of ``trackdeg run`` (a real process: Prefect's console handler writes to the
# process's stderr, which CliRunner does not capture)
# --------------------------------------------------------------------------------------
def trackdeg_run(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "COLUMNS": "200"}
    env.pop("PREFECT_API_URL", None)  # its own temporary server, in the session's PREFECT_HOME
    command = [sys.executable, "-c", "from trackdeg.cli import app; app(prog_name='trackdeg')"]
    return subprocess.run([*command, "run", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


@pytest.mark.slow
def test_cli_run_console_is_quiet_and_verbose_brings_the_task_lines_back(network: dict[str, Path],
                                                                         tmp_path: Path) -> None:
    files = [str(network["profile"]), str(network["operations"])]
    quiet = trackdeg_run(*files, "--db", f"sqlite:///{tmp_path / 'q.db'}", "--out", str(tmp_path / "q"), cwd=tmp_path)
    assert quiet.returncode == 0, quiet.stdout + quiet.stderr
    both = quiet.stdout + quiet.stderr
    assert "Top 4 hotspots, run 1" in quiet.stdout
    assert "mcap: " in quiet.stdout
    assert "prefect: waited " in quiet.stdout  # for its temporary server
    for noise in ("Finished in state", "Beginning flow run", "Starting temporary server", "Stopping temporary server",
                  "Traceback", "Error", "ERROR", "WARNING"):
        assert noise not in both, noise
    # the temporary server stopped only after it had recorded every task run: nothing failed in
    # its own log either (stopping it while it wrote logged "Error flushing 1 events" + a traceback)
    from trackdeg.cli.run import TEMPORARY_SERVER_LOG

    server_log = (Path(os.environ["PREFECT_HOME"]) / TEMPORARY_SERVER_LOG).read_text()
    assert "Error" not in server_log, server_log[-3000:]
    assert "Traceback" not in server_log, server_log[-3000:]
    loud = trackdeg_run(*files, "--db", f"sqlite:///{tmp_path / 'v.db'}", "--out", str(tmp_path / "v"),
                        "--verbose", cwd=tmp_path)
    assert loud.returncode == 0, loud.stdout + loud.stderr
    # one line per task run: ingest, the 2 evaluate batches (cached now), store, recordings,
    # artifact; and the flow's
    assert loud.stderr.count("Finished in state") == 7, loud.stderr
    assert loud.stderr.count("Task run 'evaluate-batch from") == 2, loud.stderr
    assert "Traceback" not in loud.stderr
    assert "rror flushing" not in loud.stderr
    assert "rror flushing" not in (Path(os.environ["PREFECT_HOME"]) / TEMPORARY_SERVER_LOG).read_text()


@pytest.mark.slow
def test_cli_run_bad_input_in_prefect_mode_is_one_message(network: dict[str, Path], tmp_path: Path) -> None:
    bad_ops = tmp_path / "ops.csv"
    text = Path(network["operations"]).read_text().splitlines()
    bad_ops.write_text("\n".join([text[0], text[1].replace("80.0", "-80.0", 1), *text[2:]]) + "\n")
    res = trackdeg_run(str(network["profile"]), str(bad_ops), "--db", f"sqlite:///{tmp_path / 'b.db'}",
                       "--out", str(tmp_path / "out"), cwd=tmp_path)
    assert res.returncode == 2, res.stdout + res.stderr
    assert "ops.csv, row 2, column 'speed_kmh'" in res.stderr
    assert res.stderr.count("error:") == 1
    for noise in ("Traceback", "Encountered exception", "Finished in state", "InputError("):
        assert noise not in res.stdout + res.stderr, noise
    assert not (tmp_path / "out").exists()


def test_cli_run_prints_user_strings_literally(tmp_path: Path) -> None:
    files = write_network(tmp_path / "net", SMALL_KM, SMALL_SEED)
    odd_line, odd_traffic = "[bold red]L1[/]", "[link=x]fast[/link]"
    for key in ("profile", "operations"):
        text = Path(files[key]).read_text().replace("L001", odd_line)
        Path(files[key]).write_text(text.replace("high_speed", odd_traffic) if key == "operations" else text)
    out = CliRunner().invoke(app, ["run", "--no-prefect", "--jobs", "1", str(files["profile"]),
                                   str(files["operations"]), "--db", f"sqlite:///{tmp_path / 's.db'}",
                                   "--out", str(tmp_path / "out")])
    assert out.exit_code == 0, out.output
    assert odd_line in out.stdout
    frame = hotspots(f"sqlite:///{tmp_path / 's.db'}")
    assert odd_line in set(frame["line_id"])
    if odd_traffic in set(frame["worst_traffic"].head(10)):
        assert odd_traffic in out.stdout


# --------------------------------------------------------------------------------------
# The store's password is never a flow parameter
# --------------------------------------------------------------------------------------
def _flow_run_parameters(flow_run_id: object) -> dict[str, object]:
    from prefect.client.orchestration import get_client

    with get_client(sync_client=True) as client:
        return dict(client.read_flow_run(flow_run_id).parameters)  # type: ignore[arg-type]


def test_flow_refuses_a_db_url_with_a_password(network: dict[str, Path], tmp_path: Path) -> None:
    from trackdeg.errors import FlowParameterError
    from trackdeg.orchestration.flow import rank_network, store_url

    with pytest.raises(FlowParameterError, match="carries a password") as info:
        rank_network(str(network["profile"]), str(network["operations"]),
                     db_url="postgresql+psycopg://trackdeg:s3cret@127.0.0.1:1/store", out_dir=str(tmp_path / "out"))
    assert "s3cret" not in str(info.value)
    assert "db_url_secret" in str(info.value)
    assert not (tmp_path / "out").exists()
    with pytest.raises(FlowParameterError, match="not both"):
        store_url("sqlite:///a.db", "some-block")
    with pytest.raises(FlowParameterError, match="no-such-block"):
        store_url(None, "no-such-block")
    assert store_url(None, None) is None
    assert store_url("sqlite:///a.db", None) == "sqlite:///a.db"


def test_flow_reads_the_store_url_from_a_secret_block(network: dict[str, Path], tmp_path: Path) -> None:
    from prefect.blocks.system import Secret

    from trackdeg.orchestration.flow import rank_network

    url = f"sqlite:///{tmp_path / 'secret.db'}"
    Secret(value=url).save("trackdeg-test-store-url", overwrite=True)
    state = rank_network(str(network["profile"]), str(network["operations"]), db_url_secret="trackdeg-test-store-url",
                         recordings=False, return_state=True)
    result = state.result()
    assert len(runs(url)) == 1
    assert runs(url)["run_key"].iloc[0] == result.run_key
    parameters = _flow_run_parameters(state.state_details.flow_run_id)
    assert parameters["db_url_secret"] == "trackdeg-test-store-url"
    assert parameters.get("db_url") is None
    assert "secret.db" not in json.dumps(parameters, default=str)


def test_cli_run_with_a_password_keeps_it_out_of_the_flow_parameters(network: dict[str, Path], pg_url: str,
                                                                     tmp_path: Path) -> None:
    """The test server trusts local connections, so a password in the URL is accepted and ignored:
    it shows where the URL travels."""
    import sqlalchemy as sa
    from prefect.client.orchestration import get_client
    from prefect.client.schemas.filters import FlowRunFilter, FlowRunFilterName
    from prefect.client.schemas.sorting import FlowRunSort

    with_password = sa.make_url(pg_url).set(password="s3cret-pw").render_as_string(hide_password=False)
    out = CliRunner().invoke(app, ["run", str(network["profile"]), str(network["operations"]), "--db", with_password,
                                   "--out", str(tmp_path / "rec"), "--label", "password-test"])
    assert out.exit_code == 0, out.output
    assert "s3cret-pw" not in out.output
    assert os.environ.get("TRACKDEG_DB_URL") is None  # put there only for the run
    assert len(runs(pg_url)) >= 1
    with get_client(sync_client=True) as client:
        flow_runs = client.read_flow_runs(sort=FlowRunSort.START_TIME_DESC, limit=5,
                                          flow_run_filter=FlowRunFilter(name=FlowRunFilterName(like_="")))
    mine = [fr for fr in flow_runs if fr.parameters.get("label") == "password-test"]
    assert mine, [fr.parameters for fr in flow_runs]
    assert mine[0].parameters.get("db_url") is None
    assert "s3cret-pw" not in json.dumps([fr.parameters for fr in flow_runs], default=str)
