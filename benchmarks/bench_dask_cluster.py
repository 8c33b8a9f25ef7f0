"""``trackdeg run --no-prefect --dask tcp://...`` on separately started Dask workers: the
speed-up of 2 worker processes over 1 (issue 17: >= 1.8 on the whole run).

    .venv/bin/python benchmarks/bench_dask_cluster.py [--km 100] [--repeat 1]

For each configuration (1, then 2 workers; with ``--repeat N`` the pairs alternate the order) a
``dask scheduler`` and ``dask worker --nworkers 1 --nthreads 1`` processes are started by the
``distributed`` CLI on 127.0.0.1 (``tests/processes.py``: own sessions, stopped by PID), the
workers are awaited, and the whole command a user types is timed: ``trackdeg run --no-prefect
--dask tcp://127.0.0.1:PORT PROFILE OPERATIONS --db sqlite:///... --out ...`` (mapping, harmonic
calibration, solves on the cluster, store, recordings). The network is ``trackdeg synth --km K
--seed 2026`` (Parquet). Printed: the wall time of each run, the step times the run reports
(``--json``), each worker process's peak RSS and the ratio per pair; whether both runs of a
pair stored the same ranking.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from processes import Processes, free_port, process_environment, wait_for  # noqa: E402

BIN = Path(sys.executable).parent


def run_on_cluster(workers: int, files: tuple[Path, Path], tmp: Path, env: dict[str, str]) -> dict[str, object]:
    """One timed ``trackdeg run`` on a fresh cluster of ``workers`` worker processes."""
    from distributed import Client

    from trackdeg.pipeline.executors import malloc_environment

    here = tmp / f"cluster-{workers}-{time.monotonic_ns()}"
    processes = Processes(here / "logs")
    try:
        port = free_port()
        scheduler = f"tcp://127.0.0.1:{port}"
        processes.start("dask-scheduler", [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                           "--no-dashboard"], env)
        for k in range(workers):
            cwd = here / f"w{k}"
            cwd.mkdir(parents=True)
            processes.start(f"dask-worker-{k}", [str(BIN / "dask"), "worker", scheduler, "--nworkers", "1",
                                                 "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                                                 "--local-directory", str(cwd)],
                            {**env, **malloc_environment()}, cwd)
        with Client(scheduler, timeout=30) as client:
            wait_for(f"{workers} Dask workers",
                     lambda: len(client.scheduler_info(n_workers=-1)["workers"]) == workers, processes, 120)
            db = here / "store.db"
            t0 = time.perf_counter()
            done = subprocess.run([str(BIN / "trackdeg"), "run", "--no-prefect", "--dask", scheduler, str(files[0]),
                                   str(files[1]), "--db", f"sqlite:///{db}", "--out", str(here / "out"), "--json"],
                                  env=env, cwd=here, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - t0
            peaks = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB
        if done.returncode != 0:
            raise SystemExit(f"trackdeg run failed ({done.returncode}):\n{done.stderr[-3000:]}\n{processes.tail()}")
        report = json.loads(done.stdout)
        ranking = [(h.get("hotspot_key"), h.get("rank"), h.get("score_J_per_year")) for h in report["top"]]
        return {"workers": workers, "wall_s": wall, "timings": report["timings_s"], "ranking": ranking,
                "evaluations": report["n_evaluations"], "worker_peak_MiB": sorted(v / 1024 for v in peaks.values())}
    finally:
        processes.stop_all()
        shutil.rmtree(here, ignore_errors=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--km", type=float, default=100.0)
    ap.add_argument("--repeat", type=int, default=1)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        env = process_environment(tmp / "prefect-home")
        net = tmp / "net"
        subprocess.run([str(BIN / "trackdeg"), "synth", str(net), "--km", str(args.km), "--seed", "2026",
                        "--format", "parquet"], env=env, check=True, capture_output=True)
        files = (next(net.glob("profile*")), next(net.glob("operations*")))
        print(f"{args.km:g} km network: {files[0].name}, {files[1].name}", flush=True)
        for i in range(args.repeat):
            order = (1, 2) if i % 2 == 0 else (2, 1)
            got = {w: run_on_cluster(w, files, tmp, env) for w in order}
            same = got[1]["ranking"] == got[2]["ranking"]
            for w in order:
                t = got[w]["timings"]
                steps = ", ".join(f"{k} {v:.1f} s" for k, v in t.items() if isinstance(v, (int, float)))
                peak = ", ".join(f"{m:.0f}" for m in got[w]["worker_peak_MiB"])
                print(f"pair {i + 1}: {w} worker(s): {got[w]['wall_s']:.1f} s, {got[w]['evaluations']} evaluations, "
                      f"peak RSS per worker {peak} MiB ({steps})", flush=True)
            print(f"pair {i + 1}: speed-up 2 vs 1 workers {got[1]['wall_s'] / got[2]['wall_s']:.2f} "
                  f"(same ranking: {same})", flush=True)


if __name__ == "__main__":
    main()
