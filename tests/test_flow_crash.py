"""Crash and re-run: a ``rank-network`` run killed part-way (SIGKILL, a real subprocess) and run
again gives the result of an uninterrupted run, writes the run once, and re-solves only what
the killed run had not finished (the evaluate-batch tasks' persisted cache: whole batches)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from trackdeg.pipeline import jobs as run_jobs
from trackdeg.pipeline import orchestrator
from trackdeg.pipeline import steps as pipeline
from trackdeg.store import hotspots, runs
from trackdeg.testing.synthetic import write_network

# 1 km, seed 1: 4 sections, 10 evaluations (each solve at checked harmonics: ~0.3 s)
CRASH_KM, CRASH_SEED = 1.0, 1
#: Solves per evaluate-batch task: 4 batches.
BATCH = 3
#: Extra seconds per solve in the first (killed) run, so that it is part-way when killed.
SLOW_SOLVE_S = 0.25
#: Kill once this many batch results are in the task cache.
KILL_AFTER = 2

# Runs the flow in a fresh interpreter. argv: profile operations db out counter slow_s batch.
# evaluate_section is wrapped to count the solves that really run (a cached task does not
# call it) and, for the first run, to be slow; one local worker, so that the batches solve in
# this process (where the wrapper is).
SCRIPT = """
import sys, time
from trackdeg.pipeline import steps as pipeline
import trackdeg.orchestration.flow as flows
flows.LOCAL_WORKERS = 1
profile, operations, db, out, counter, slow, batch = sys.argv[1:8]
inner = pipeline.evaluate_section

def counted(section, traffic, *args, **kwargs):
    result = inner(section, traffic, *args, **kwargs)
    time.sleep(float(slow))
    with open(counter, "a") as f:
        f.write(section.key + " " + traffic.name + "\\n")
    return result

pipeline.evaluate_section = counted
from trackdeg.orchestration.flow import rank_network
result = rank_network(profile, operations, db_url=db, out_dir=out, batch_size=int(batch))
print("RUN", result.run_id, result.created, result.run_key)
from trackdeg.cli.run import stop_temporary_server
stop_temporary_server()  # sends the last events first
"""


def run_env(tmp: Path) -> dict[str, str]:
    env = dict(os.environ)
    # the session's PREFECT_HOME (conftest; its server database is reused: ~6 s instead of ~16 s
    # to start), this test's own result cache
    env.update(PREFECT_LOCAL_STORAGE_PATH=str(tmp / "cache"),
               OPENBLAS_NUM_THREADS="1", PREFECT_SERVER_ANALYTICS_ENABLED="false", DO_NOT_TRACK="1",
               PREFECT_LOGGING_LEVEL="WARNING", PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS="120")
    return env


def start(tmp: Path, files: dict[str, Path], url: str, counter: Path, slow: float) -> subprocess.Popen[str]:
    args = [sys.executable, "-c", SCRIPT, str(files["profile"]), str(files["operations"]), url,
            str(tmp / "out"), str(counter), str(slow), str(BATCH)]
    # own session: SIGKILL to the group also ends the temporary Prefect server it started
    return subprocess.Popen(args, env=run_env(tmp), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)


def lines(path: Path) -> list[str]:
    return path.read_text().splitlines() if path.exists() else []


@pytest.mark.slow
def test_killed_run_reruns_to_the_same_result_reusing_finished_solves(tmp_path: Path) -> None:
    files = write_network(tmp_path / "net", CRASH_KM, CRASH_SEED)
    url = f"sqlite:///{tmp_path / 'store.db'}"
    mapped = pipeline.load_and_map(files["profile"], files["operations"])
    n_jobs = len(run_jobs.evaluation_jobs(mapped))
    assert n_jobs == 10
    n_batches = -(-n_jobs // BATCH)

    first_counter = tmp_path / "first.txt"
    proc = start(tmp_path, files, url, first_counter, SLOW_SOLVE_S)
    deadline = time.monotonic() + 90
    try:
        while len(list((tmp_path / "cache").glob("evaluate-batch-*"))) < KILL_AFTER:
            assert proc.poll() is None, f"the run ended before it was killed:\n{proc.stdout.read()}"  # type: ignore[union-attr]
            assert time.monotonic() < deadline, "no evaluate results cached within 90 s"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        proc.stdout.close()  # type: ignore[union-attr]
    assert proc.returncode == -signal.SIGKILL
    cached = len(list((tmp_path / "cache").glob("evaluate-batch-*")))
    done_before_kill = len(lines(first_counter))
    assert KILL_AFTER <= cached < n_batches
    assert not (tmp_path / "out").exists(), "nothing recorded by the killed run"

    second_counter = tmp_path / "second.txt"
    proc = start(tmp_path, files, url, second_counter, 0.0)
    output, _ = proc.communicate(timeout=120)
    assert proc.returncode == 0, output
    assert "RUN 1 True" in output
    resolved = lines(second_counter)
    # only the batches the killed run had not cached ran again, each solve once (a result file
    # being written at the instant of the kill may be unreadable and its batch run again: + 1)
    sizes = sorted(min(BATCH, n_jobs - i) for i in range(0, n_jobs, BATCH))  # the last batch may be short
    fewest, most = sum(sizes[:n_batches - cached]), sum(sizes[::-1][:n_batches - cached + 1])
    assert fewest <= len(resolved) <= most, output
    assert len(set(resolved)) == len(resolved)
    assert BATCH * cached >= done_before_kill - BATCH  # a batch may finish between its count and its cache write

    # the same as an uninterrupted run, stored once
    ref_url = f"sqlite:///{tmp_path / 'ref.db'}"
    reference = orchestrator.evaluate_network(files["profile"], files["operations"], ref_url, tmp_path / "ref",
                                          recordings=False)
    got, want = hotspots(url), hotspots(ref_url)
    assert list(got["hotspot_key"]) == list(want["hotspot_key"])
    assert list(got["rank"]) == list(want["rank"])
    assert list(got["score_J_per_year"]) == pytest.approx(list(want["score_J_per_year"]), rel=1e-12)
    stored = runs(url)
    assert len(stored) == 1
    assert stored["run_key"].iloc[0] == reference.run_key
    assert stored["n_evaluations"].iloc[0] == n_jobs
    assert got["hotspot_key"].is_unique
    stem = f"run-1-{reference.run_key[:8]}"
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [f"{stem}.mcap", f"{stem}.rrd"]
