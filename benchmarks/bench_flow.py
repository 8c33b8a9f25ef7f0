"""Throughput of the network ranking: evaluations (sections x traffic classes) per second,
seconds per step and peak memory, on the sample network and on synthetic networks.

    .venv/bin/python benchmarks/bench_flow.py                     # sample + 100 km, Prefect flow
    .venv/bin/python benchmarks/bench_flow.py --km 1000           # issue 6 target: <= 15 min, <= 2 GB
    .venv/bin/python benchmarks/bench_flow.py --km 100 --batch 10  # 10 solves per Prefect task
    .venv/bin/python benchmarks/bench_flow.py --km 20 --runner plain --jobs 2
    .venv/bin/python benchmarks/bench_flow.py --km 20 --dask-compare   # 1 vs 2 Dask workers
    .venv/bin/python benchmarks/bench_flow.py --km 100 --no-sample --dask-compare --repeat 3

Each case runs in its own Python process (fresh temporary Prefect server, empty task cache,
fresh SQLite store), so its peak RSS (``ru_maxrss``) is the case's own. Runners:

- ``prefect`` (default): the ``rank-network`` flow, ``ThreadPoolTaskRunner(--jobs)``;
- ``plain``: :func:`trackdeg.pipeline.orchestrator.evaluate_network`, ``--jobs`` forked processes;
- ``--dask-compare``: the plain pipeline on a ``distributed.LocalCluster`` of 1 then 2 worker
  processes (one thread each); with ``--repeat N`` the pair N times, alternating, and the
  whole-run and per-step speed-ups of each pair and their median.

Steps: ``map_s`` (validation, ingest and sections, with the N1/N3 calibration), ``profiles_s``
(the stored profiles, built during the mapping pass; before 2026-12-15 a second pass over the
file), ``solve_s``, ``store_s``, ``recordings_s``; ``total_s`` excludes the Prefect server start,
which ``wall_s`` includes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"
SEED = 2026


def network_files(km: float | None, workdir: Path) -> tuple[Path, Path]:
    """The sample's files (``km`` None) or a synthetic network of ``km`` km written into ``workdir``."""
    if km is None:
        return SAMPLE / "profile.csv", SAMPLE / "operations.csv"
    from trackdeg.testing.synthetic import write_network

    files = write_network(workdir / f"net-{km:g}km", km, SEED)
    return files["profile"], files["operations"]


def run_case(km: float | None, runner: str, jobs: int, workdir: Path, dask_workers: int = 0,
             batch: int = 0) -> dict[str, Any]:
    """One case in this process; returns its figures."""
    from trackdeg.pipeline.executors import tune_allocator

    tune_allocator()  # as the ``trackdeg`` command does for ``trackdeg run``
    os.environ["PREFECT_HOME"] = str(workdir / "prefect")
    os.environ["PREFECT_LOCAL_STORAGE_PATH"] = str(workdir / "cache")
    os.environ.setdefault("PREFECT_LOGGING_LEVEL", "WARNING")
    profile, operations = network_files(km, workdir)
    url = f"sqlite:///{workdir / 'bench.db'}"
    t0 = time.perf_counter()
    if dask_workers:
        from distributed import Client, LocalCluster

        from trackdeg.pipeline.executors import malloc_environment
        from trackdeg.pipeline.orchestrator import evaluate_network

        os.environ.update(malloc_environment())  # the workers' allocator, as docker-compose.yml sets it

        with LocalCluster(n_workers=dask_workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            result = evaluate_network(profile, operations, url, workdir / "out", dask_address=client)
    elif runner == "plain":
        from trackdeg.pipeline.orchestrator import evaluate_network

        result = evaluate_network(profile, operations, url, workdir / "out", jobs=jobs)
    else:
        from prefect.task_runners import ThreadPoolTaskRunner

        from trackdeg.orchestration.flow import rank_network

        flow = rank_network.with_options(task_runner=ThreadPoolTaskRunner(max_workers=jobs))
        result = flow(str(profile), str(operations), db_url=url, out_dir=str(workdir / "out"),
                      batch_size=batch or None)
    wall = time.perf_counter() - t0
    t = result.timings
    return {
        "case": "sample" if km is None else f"{km:g} km",
        "runner": (f"dask x{dask_workers}" if dask_workers else f"{runner} x{jobs}")
        + (f" batch {batch}" if batch > 1 else " batch auto" if batch == 0 else ""),
        "sections": result.n_sections,
        "evaluations": result.n_evaluations,
        "evaluations_per_s": result.n_evaluations / t["solve_s"] if t["solve_s"] > 0 else None,
        "end_to_end_evaluations_per_s": result.n_evaluations / t["total_s"],
        "wall_s": wall,
        **{k: round(v, 3) for k, v in t.items()},
        "peak_rss_MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,  # KiB -> MiB (Linux)
    }


def spawn_case(km: float | None, runner: str, jobs: int, dask_workers: int = 0, batch: int = 0) -> dict[str, Any]:
    """:func:`run_case` in a fresh interpreter (own peak RSS, own Prefect server and cache)."""
    with tempfile.TemporaryDirectory(prefix="bench_flow_") as tmp:
        args = [sys.executable, __file__, "--single", "--runner", runner, "--jobs", str(jobs),
                "--dask-workers", str(dask_workers), "--workdir", tmp, "--batch", str(batch)]
        if km is not None:
            args += ["--km", str(km)]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1", "RERUN_ANALYTICS": "0",
               "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120"}
        proc = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"case {km} {runner} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
        line = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")][-1]
        return json.loads(line)


def dask_speedup(one: dict[str, Any], two: dict[str, Any]) -> dict[str, Any]:
    """Time with 1 worker / time with 2, per step and for the whole run (``total_s``)."""
    steps = {"map": "map_s", "solve": "solve_s", "store": "store_s", "recordings": "recordings_s", "total": "total_s"}
    return {"case": one["case"], **{k: one[v] / two[v] for k, v in steps.items() if two.get(v)}}


def show(rows: list[dict[str, Any]]) -> None:
    """The figures as a table."""
    cols = ["case", "runner", "sections", "evaluations", "evaluations_per_s", "map_s", "profiles_s", "solve_s",
            "store_s", "recordings_s", "total_s", "wall_s", "peak_rss_MB"]
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join(f"{r[c]:.2f}" if isinstance(r.get(c), float) else str(r.get(c)) for c in cols))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--km", type=float, action="append", help="synthetic network length(s) [km]")
    parser.add_argument("--no-sample", action="store_true", help="skip the sample network")
    parser.add_argument("--runner", choices=["prefect", "plain"], default="prefect")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--dask-compare", action="store_true", help="1 vs 2 Dask worker processes")
    parser.add_argument("--repeat", type=int, default=1, help="with --dask-compare: this many 1-then-2 pairs")
    parser.add_argument("--batch", type=int, default=0,
                        help="solves per Prefect evaluate task (flow batch_size; 0 = the flow's automatic choice)")
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--single", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--dask-workers", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--workdir", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.single:
        km = args.km[0] if args.km else None
        print(json.dumps(run_case(km, args.runner, args.jobs, args.workdir, args.dask_workers, args.batch)))
        return
    cases: list[float | None] = ([] if args.no_sample else [None]) + (args.km or ([] if args.no_sample else [100.0]))
    rows = []
    speedups: list[dict[str, Any]] = []
    for km in cases:
        for _ in range(args.repeat if args.dask_compare else 1):
            if args.dask_compare:
                pair = [spawn_case(km, "plain", 1, dask_workers=n) for n in (1, 2)]
                rows += pair
                speedups.append(dask_speedup(pair[0], pair[1]))
                show(pair)
                print("speed-up 1 -> 2 workers:", " ".join(f"{k}={v:.2f}" for k, v in speedups[-1].items()
                                                           if k != "case"))
            else:
                rows.append(spawn_case(km, args.runner, args.jobs, batch=args.batch))
                show(rows[-1:])
            sys.stdout.flush()
    print()
    show(rows)
    if speedups:
        print()
        for case in dict.fromkeys(s["case"] for s in speedups):
            mine = [s for s in speedups if s["case"] == case]
            print(f"{case}: median speed-up over {len(mine)} pair(s):",
                  " ".join(f"{k}={statistics.median(s[k] for s in mine):.2f}" for k in mine[0] if k != "case"),
                  "| whole run each:", ", ".join(f"{s['total']:.2f}" for s in mine))
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
