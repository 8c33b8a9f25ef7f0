"""``trackdeg run --no-prefect --dask tcp://HOST:PORT`` on a real multi-process Dask cluster.

Real processes, each started here and stopped by PID (with its descendants) at the end, pass or
fail: ``dask scheduler --host 127.0.0.1 --port <free>`` and two ``dask worker tcp://...
--nworkers 1 --nthreads 1`` (the ``distributed`` CLI, no LocalCluster), as on separate machines:

- each worker runs in its own working folder, not the client's;
- the client's folder (the input files, the store, ``--out``, its ``TMPDIR``) does not exist for
  the workers:
  where this process may (root, ``unshare``, as in CI) each worker runs in a mount namespace of
  its own with an empty tmpfs mounted over that folder; everywhere, an audit hook installed in
  every worker (``sys.addaudithook``) records every file a worker opens under it, and there
  must be none.

The run must exit 0 and store the same ranking as a serial ``--no-prefect --jobs 1`` run of the
same files, and both workers must have executed the run's tasks (calibrations and solves). The
peak RSS of each worker process is printed (``pytest -s``; figures in docs/SCALING.md).
"""

from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pytest

from processes import Processes, free_port, process_environment, wait_for
from trackdeg.testing.synthetic import write_network

#: Tests that start a Dask scheduler and worker processes (the ``distributed`` CLI).
dask_cluster = pytest.mark.dask_cluster

BIN = Path(sys.executable).parent
#: The network: 1 km synthetic, 4 tracks, 4 ranked hotspots, 10 evaluations (seed 5 of 2 km: ~40 s more
#: of harmonic calibration per run).
KM, SEED = 1.0, 1
START_TIMEOUT_S = 90
RUN_TIMEOUT_S = 600


def base_env(tmp: Path) -> dict[str, str]:
    return process_environment(tmp / "prefect-home")


def can_hide(folder: Path) -> bool:
    """True if this process can start a program in a mount namespace of its own (root with
    ``unshare``, as in CI), where a tmpfs over ``folder`` hides it."""
    if os.geteuid() != 0 or shutil.which("unshare") is None or shutil.which("mount") is None:
        return False
    done = subprocess.run(hidden(folder, ["true"]), capture_output=True, check=False)
    return done.returncode == 0


def hidden(folder: Path, argv: list[str]) -> list[str]:
    """``argv`` run (exec'd: same PID) in a new mount namespace where ``folder`` is an empty tmpfs."""
    return ["unshare", "--mount", "--propagation", "private", "sh", "-c",
            'mount -t tmpfs -o size=1m tmpfs "$0" && exec "$@"', str(folder), *argv]


# --------------------------------------------------------------------------------------
# Run on the workers (pickled by value: nested functions and lambdas)
# --------------------------------------------------------------------------------------
def watch_opens(folder: str) -> Callable[..., int]:
    """A function for ``Client.run``: installs an audit hook in the worker that records each
    path under ``folder`` the worker process opens (``open``, ``os.open``, ``io.open``)."""

    def install(dask_worker: Any) -> int:
        import os as _os
        import sys as _sys

        opened: list[str] = []

        def hook(event: str, args: tuple[Any, ...]) -> None:
            if event == "open" and args and isinstance(args[0], (str, bytes, _os.PathLike)):
                path = str(Path(_os.fsdecode(args[0])).absolute())
                if path == folder or path.startswith(folder + _os.sep):
                    opened.append(path)

        _sys.addaudithook(hook)
        dask_worker.trackdeg_opened = opened
        return _os.getpid()

    return install


def report_of(dask_worker: Any) -> dict[str, Any]:
    """What a worker did: the prefixes of the tasks it executed (count each), the files under
    the client's folder it opened, its peak RSS [KiB], its working folder."""
    import os as _os
    import resource as _resource

    from dask.utils import key_split

    executed: dict[str, int] = {}
    for entry in dask_worker.state.log:
        key, start, finish = entry[0], entry[1], entry[2]
        if start == "executing" and finish == "memory":
            prefix = key_split(key)
            executed[prefix] = executed.get(prefix, 0) + 1
    return {"executed": executed, "executed_count": dask_worker.state.executed_count,
            "opened": list(getattr(dask_worker, "trackdeg_opened", ["(no audit hook)"])),
            "maxrss_kib": _resource.getrusage(_resource.RUSAGE_SELF).ru_maxrss, "cwd": str(Path.cwd()),
            "pid": _os.getpid()}


def stored_ranking(url: str) -> tuple[list[tuple[str, int]], list[float], list[str]]:
    import sqlalchemy as sa

    from trackdeg.store import hotspots

    frame = hotspots(url)
    engine = sa.create_engine(url)
    try:
        with engine.connect() as conn:
            keys = [str(r[0]) for r in conn.execute(sa.text("SELECT run_key FROM runs ORDER BY id"))]
    finally:
        engine.dispose()
    return (list(zip(frame["hotspot_key"], frame["rank"].astype(int), strict=True)),
            [float(x) for x in frame["score_J_per_year"]], keys)


def trackdeg_run(client_dir: Path, env: Mapping[str, str], files: Mapping[str, Path], db: Path, out: Path,
                 *extra: str) -> subprocess.CompletedProcess[str]:
    argv = [str(BIN / "trackdeg"), "run", "--no-prefect", str(files["profile"]), str(files["operations"]),
            "--db", f"sqlite:///{db}", "--out", str(out), *extra]
    return subprocess.run(argv, env=dict(env), cwd=client_dir, capture_output=True, text=True,
                          timeout=RUN_TIMEOUT_S, check=False)


# --------------------------------------------------------------------------------------
# The test
# --------------------------------------------------------------------------------------
@dask_cluster
def test_run_on_a_dask_cluster_of_worker_processes(tmp_path: Path) -> None:
    import cloudpickle
    from distributed import Client

    from trackdeg.pipeline.executors import malloc_environment

    # this module's functions travel to the workers by value (the workers cannot import it)
    cloudpickle.register_pickle_by_value(sys.modules[__name__])

    client_dir = tmp_path / "client"  # the inputs, the stores, --out: only the client sees them
    files = write_network(client_dir / "net", KM, SEED)
    env = base_env(tmp_path)
    client_env = {**env, "TMPDIR": str(client_dir / "tmp")}  # the client's temporary files: hidden too
    (client_dir / "tmp").mkdir()
    processes = Processes(tmp_path / "logs")
    hide = can_hide(client_dir)
    try:
        port = free_port()
        scheduler = f"tcp://127.0.0.1:{port}"
        (tmp_path / "scheduler").mkdir()
        processes.start("dask-scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                                           str(port), "--no-dashboard"], env, tmp_path / "scheduler")
        for k in (1, 2):
            cwd = tmp_path / "workers" / f"w{k}"
            cwd.mkdir(parents=True)
            argv = [str(BIN / "dask"), "worker", scheduler, "--nworkers", "1", "--nthreads", "1",
                    "--host", "127.0.0.1", "--name", f"w{k}", "--no-dashboard", "--local-directory", str(cwd)]
            processes.start(f"dask-worker-{k}", hidden(client_dir, argv) if hide else argv,
                            {**env, **malloc_environment(), "PREFECT_HOME": str(cwd / "prefect-home")}, cwd)

        # the serial reference while the cluster starts
        serial = trackdeg_run(client_dir, client_env, files, client_dir / "serial.db", client_dir / "out-serial",
                              "--jobs", "1")
        assert serial.returncode == 0, serial.stdout[-3000:] + serial.stderr[-3000:]

        with Client(scheduler, timeout=30) as client:
            wait_for("2 Dask workers", lambda: len(client.scheduler_info(n_workers=-1)["workers"]) == 2, processes,
                     START_TIMEOUT_S)
            client.run(watch_opens(str(client_dir)))
            sees = client.run(lambda: Path(files["profile"]).exists())
            assert len(sees) == 2
            if hide:
                assert not any(sees.values()), "the workers see the client's input files"
            before = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)

            t0 = time.monotonic()
            done = trackdeg_run(client_dir, client_env, files, client_dir / "dask.db", client_dir / "out-dask",
                                "--dask", scheduler)
            elapsed = time.monotonic() - t0
            assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:] + processes.tail()
            reports = client.run(report_of)

        # the same ranking, the same run (inputs and parameters)
        got, want = stored_ranking(f"sqlite:///{client_dir / 'dask.db'}"), \
            stored_ranking(f"sqlite:///{client_dir / 'serial.db'}")
        assert len(want[0]) >= 3
        assert got[0] == want[0]
        assert got[1] == pytest.approx(want[1], rel=1e-12)
        assert got[2] == want[2]
        assert len(list((client_dir / "out-dask").glob("run-*.mcap"))) == 1

        # both workers ran the run's tasks, in their own folders, and opened nothing of the client's
        assert len(reports) == 2
        for address, rep in reports.items():
            assert rep["executed_count"] > 0, (address, rep)
            assert sum(rep["executed"].values()) > 0, (address, rep)
            assert rep["opened"] == [], (address, rep["opened"])
            assert not Path(rep["cwd"]).is_relative_to(client_dir)
        prefixes = {p for rep in reports.values() for p in rep["executed"]}
        assert "solve_jobs" in prefixes, prefixes
        assert sum(rep["executed"].get("solve_jobs", 0) for rep in reports.values()) >= 2
        for address, rep in sorted(reports.items()):
            print(f"\n{address}: pid {rep['pid']}, peak RSS {before[address] / 1024:.0f} MiB idle -> "
                  f"{rep['maxrss_kib'] / 1024:.0f} MiB after the run; tasks {rep['executed']}", flush=True)
        print(f"dask run: {elapsed:.1f} s; the client's folder hidden from the workers: {hide}", flush=True)
    finally:
        processes.stop_all()
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
    for s in processes.started:
        assert s.proc.poll() is not None, f"{s.name} (pid {s.proc.pid}) is still running"
