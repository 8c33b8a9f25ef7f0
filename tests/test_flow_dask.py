"""The ``rank-network`` flow with its solves on a Dask cluster through prefect-dask's
``DaskTaskRunner``: a ``LocalCluster`` of 2 worker processes gives the same ranking as the
default (thread) runner.

Dask workers must report their task runs to a Prefect API; without one every worker process
starts its own temporary server (STACK_NOTES). So this module starts one real
``prefect server start`` (SQLite, ~15 s) and points the test process and the workers at it.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Iterator
from pathlib import Path

import pytest

from trackdeg.pipeline.orchestrator import evaluate_network
from trackdeg.store import hotspots
from trackdeg.testing.synthetic import write_network

SMALL_KM, SMALL_SEED = 1.0, 1  # 4 sections, 10 evaluations
SERVER_START_TIMEOUT_S = 90


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def prefect_api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """URL of a Prefect server started for this module (own PREFECT_HOME, SQLite)."""
    home = tmp_path_factory.mktemp("prefect-server")
    port = free_port()
    env = {**os.environ, "PREFECT_HOME": str(home), "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
           "DO_NOT_TRACK": "1"}
    env.pop("PREFECT_API_URL", None)
    log = (home / "server.log").open("w")
    proc = subprocess.Popen([sys.executable, "-m", "prefect", "server", "start", "--host", "127.0.0.1",
                             "--port", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    url = f"http://127.0.0.1:{port}/api"
    try:
        deadline = time.monotonic() + SERVER_START_TIMEOUT_S
        while True:
            try:
                with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                    if r.status == 200:
                        break
            except OSError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"prefect server did not start:\n{(home / 'server.log').read_text()[-3000:]}")
            time.sleep(0.5)
        yield url
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        log.close()


@pytest.mark.slow
def test_dask_task_runner_gives_the_default_ranking(prefect_api: str, tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    from distributed import LocalCluster
    from prefect.settings import PREFECT_API_URL, PREFECT_LOCAL_STORAGE_PATH, temporary_settings

    from trackdeg.orchestration.flow import rank_network

    files = write_network(tmp_path / "net", SMALL_KM, SMALL_SEED)
    cache = tmp_path / "cache"
    # the workers are spawned with this environment: same API, same (fresh) result cache
    monkeypatch.setenv("PREFECT_API_URL", prefect_api)
    monkeypatch.setenv("PREFECT_LOCAL_STORAGE_PATH", str(cache))
    with temporary_settings({PREFECT_API_URL: prefect_api, PREFECT_LOCAL_STORAGE_PATH: str(cache)}), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        dask_url = f"sqlite:///{tmp_path / 'dask.db'}"
        result = rank_network(str(files["profile"]), str(files["operations"]), db_url=dask_url,
                              out_dir=str(tmp_path / "out"), dask_address=cluster.scheduler_address)
    # the default runner, no cache shared: the same network
    reference = evaluate_network(files["profile"], files["operations"],
                                          f"sqlite:///{tmp_path / 'ref.db'}", tmp_path / "ref", recordings=False)
    assert result.run_key == reference.run_key
    assert result.n_evaluations == reference.n_evaluations == 10
    from trackdeg.pipeline.executors import dask_batch_size

    n_batches = -(-10 // dask_batch_size(10, 2))  # batches sized for the cluster's 2 threads
    assert len(list(cache.glob("evaluate-batch-*"))) == n_batches, "every batch ran as a cached Prefect task"
    got, want = hotspots(dask_url), hotspots(f"sqlite:///{tmp_path / 'ref.db'}")
    assert list(got["hotspot_key"]) == list(want["hotspot_key"])
    assert list(got["score_J_per_year"]) == pytest.approx(list(want["score_J_per_year"]), rel=1e-12)
