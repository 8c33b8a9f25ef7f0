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

``--cli-compare`` (issue 13): the ``trackdeg run`` command itself, as a user types it, with and
without Prefect, side by side in one benchmark run (``--repeat N`` pairs, alternating which goes
first): each a fresh process, a fresh SQLite store and ``--out``; the Prefect run with its
temporary server (one ``PREFECT_HOME`` for the benchmark, so after the first start the server's
database exists, as for a user) and an empty task cache each time. The ratio is Prefect /
``--no-prefect`` wall time, the Prefect run's without the time it waited for its temporary
server (which the command prints: "prefect: waited X s for the temporary server (ready Y s
after its launch)"; the server boots while the command imports Prefect, so X < Y); also shown
without the whole start-up Y and with it. Medians over the pairs::

    .venv/bin/python benchmarks/bench_flow.py --cli-compare --km 20 --km 100 --repeat 3

Steps: ``map_s`` (validation, ingest and sections, with the N1/N3 calibration), ``profiles_s``
(the stored profiles, built during the mapping pass; before 2026-12-15 a second pass over the
file), ``solve_s``, ``store_s``, ``recordings_s``; ``total_s`` excludes the Prefect server start,
which ``wall_s`` includes.
"""

from __future__ import annotations

import argparse
import json
import os
import re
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


TRACKDEG = Path(sys.executable).with_name("trackdeg")
SERVER_LINE = re.compile(r"prefect: waited ([0-9.]+) s for the temporary server"
                         r"(?: \(ready ([0-9.]+) s after its launch\))?")
TIMINGS_LINE = re.compile(r"evaluation\(s\), [0-9.na]+ per s; (.*)$", re.MULTILINE)


def cli_case(profile: Path, operations: Path, workdir: Path, prefect_home: Path, use_prefect: bool) -> dict[str, Any]:
    """One ``trackdeg run`` in a fresh process (fresh store and --out; with Prefect: an empty
    task cache): its wall time, the server start it printed, and its step timings."""
    tag = "prefect" if use_prefect else "no-prefect"
    run_dir = Path(tempfile.mkdtemp(prefix=f"{tag}-", dir=workdir))
    args = [str(TRACKDEG), "run", str(profile), str(operations), "--db", f"sqlite:///{run_dir / 'store.db'}",
            "--out", str(run_dir / "out")] + ([] if use_prefect else ["--no-prefect"])
    env = {**os.environ, "PREFECT_HOME": str(prefect_home), "PREFECT_LOCAL_STORAGE_PATH": str(run_dir / "cache"),
           "PREFECT_SERVER_ANALYTICS_ENABLED": "false", "DO_NOT_TRACK": "1", "RERUN_ANALYTICS": "0",
           "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "120", "COLUMNS": "1000"}
    env.pop("PREFECT_API_URL", None)
    t0 = time.perf_counter()
    proc = subprocess.run(args, env=env, capture_output=True, text=True, check=False, cwd=run_dir)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(args)} failed:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    server = SERVER_LINE.search(proc.stdout)
    server_s = float(server.group(1)) if server else 0.0  # the time the run waited for the server
    startup_s = float(server.group(2)) if server and server.group(2) else server_s  # launch to healthy
    timings = {}
    found = TIMINGS_LINE.search(proc.stdout)
    if found:
        for part in found.group(1).split(", "):
            name, _, value = part.rpartition(" ")
            try:
                timings[name] = float(value.removesuffix("s"))
            except ValueError:  # not a "<step> <seconds>" part
                continue
    return {"runner": tag, "wall_s": wall, "server_start_s": server_s, "server_startup_s": startup_s,
            "wall_without_server_s": wall - server_s, "wall_without_startup_s": wall - startup_s,
            "console_lines": len((proc.stdout + proc.stderr).splitlines()), **timings}


def cli_compare(kms: list[float | None], repeat: int, workdir: Path) -> list[dict[str, Any]]:
    """``--cli-compare``: ``repeat`` alternating pairs per network; prints each pair and the medians."""
    prefect_home = workdir / "prefect-home"
    summary = []
    for n, km in enumerate(kms):
        profile, operations = network_files(km, workdir)
        case = "sample" if km is None else f"{km:g} km"
        if n == 0:  # warm-up: creates the server's database (once: every network shares it)
            cli_case(profile, operations, workdir, prefect_home, True)
        ratios = []
        for i in range(repeat):
            order = (True, False) if i % 2 == 0 else (False, True)
            pair = {flag: cli_case(profile, operations, workdir, prefect_home, flag) for flag in order}
            ratio = pair[True]["wall_without_server_s"] / pair[False]["wall_s"]
            lenient = pair[True]["wall_without_startup_s"] / pair[False]["wall_s"]
            ratios.append(ratio)
            for flag in (False, True):
                r = pair[flag]
                nan = float("nan")
                print(f"{case} | {r['runner']:10s} | wall {r['wall_s']:6.2f} s"
                      f" | waited for server {r['server_start_s']:5.2f} s (start-up {r['server_startup_s']:5.2f} s)"
                      f" | wall w/o server {r['wall_without_server_s']:6.2f} s | total_s {r.get('total_s', nan):6.2f}"
                      f" | solve_s {r.get('solve_s', nan):6.2f} | console lines {r['console_lines']}")
            print(f"{case} | pair {i + 1}: Prefect / --no-prefect wall time = {ratio:.3f} without the wait for the "
                  f"server ({lenient:.3f} without its whole start-up; "
                  f"{pair[True]['wall_s'] / pair[False]['wall_s']:.3f} with it)")
            sys.stdout.flush()
        summary.append({"case": case, "ratios": ratios, "median": statistics.median(ratios)})
    print()
    for s in summary:
        print(f"{s['case']}: ratio median {s['median']:.3f} over {len(s['ratios'])} pair(s):",
              ", ".join(f"{r:.3f}" for r in s["ratios"]))
    return summary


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
    parser.add_argument("--cli-compare", action="store_true",
                        help="trackdeg run with and without Prefect, side by side (issue 13)")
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
    if args.cli_compare:
        with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
            summary = cli_compare(args.km or [20.0], args.repeat, Path(tmp))
        if args.json:
            args.json.write_text(json.dumps(summary, indent=1))
        return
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
