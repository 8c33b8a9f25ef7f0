"""National scale (issue 17): synthetic networks of growing length through the whole flow, one
run each, in one invocation: seconds per step, evaluations per second and the peak memory of the
whole process tree (sampled), and the ratios the targets are stated in.

    .venv/bin/python benchmarks/bench_scale.py --km 100 --km 1000 --km 10000
    .venv/bin/python benchmarks/bench_scale.py --km 20 --km 100 --no-prefect   # quicker

Each case: ``trackdeg synth --km K --seed 2026 --format parquet`` (not timed), then the command a
user types, ``trackdeg run PROFILE OPERATIONS --db sqlite:///... --out ... --json`` (default:
the Prefect flow with its temporary server and ``--jobs 2``; ``--no-prefect`` for the plain
pipeline), in a fresh process with a fresh store, output folder and ``PREFECT_HOME``. Every
0.5 s the summed RSS and PSS of that process and all its descendants (the solver processes, the
temporary Prefect server) are sampled with psutil; the peaks are printed with the largest single
process and the peak RSS of the ``trackdeg run`` process itself (the flow: what streaming keeps
flat; the solver processes' peak is the costliest single solve's). The step times are the run's
own (its ``--json`` timings); ``wall_s`` is the command's.

Targets (docs/PERFORMANCE.md, "National scale"): peak memory of the tree at 10,000 km <= 1.5x
the peak at 100 km and <= 2 GB; 10,000 km <= 30 min; time ratio 1,000 -> 10,000 km <= 11.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import psutil

from peak_tree_rss import sample  # benchmarks/ is the script's folder

REPO = Path(__file__).resolve().parents[1]
TRACKDEG = str(Path(sys.executable).with_name("trackdeg"))
SEED = 2026
MIB = 2**20
#: Seconds between two samples of the tree (reading every process's smaps for PSS costs ~5 % of a core).
SAMPLE_S = 0.5


def run_sampled(cmd: list[str], env: dict[str, str], cwd: Path) -> dict[str, Any]:
    """Run ``cmd``, sampling its process tree; its stdout (JSON), exit code, wall time and peaks."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    root = psutil.Process(proc.pid)
    peak = {"rss": 0, "pss": 0, "one": 0, "one_cmd": "", "root": 0}
    out_chunks: list[str] = []

    def drain() -> None:
        assert proc.stdout is not None
        out_chunks.append(proc.stdout.read())

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    while proc.poll() is None:
        with contextlib.suppress(psutil.Error):
            rss, pss, one, one_cmd = sample([root, *root.children(recursive=True)])
            peak["rss"], peak["pss"] = max(peak["rss"], rss), max(peak["pss"], pss)
            peak["root"] = max(peak["root"], root.memory_info().rss)
            if one > peak["one"]:
                peak["one"], peak["one_cmd"] = one, one_cmd
        time.sleep(SAMPLE_S)
    reader.join()
    wall = time.perf_counter() - t0
    err = proc.stderr.read() if proc.stderr else ""
    return {"rc": proc.returncode, "wall_s": wall, "stdout": "".join(out_chunks), "stderr": err, **peak}


def case(km: float, workdir: Path, *, prefect: bool, jobs: int) -> dict[str, Any]:
    """One network of ``km`` km through ``trackdeg run``."""
    here = workdir / f"km{km:g}"
    here.mkdir(parents=True)
    env = {**os.environ, "PREFECT_HOME": str(here / "prefect"), "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
           "DO_NOT_TRACK": "1", "OPENBLAS_NUM_THREADS": "1"}
    t0 = time.perf_counter()
    subprocess.run([TRACKDEG, "synth", str(here / "net"), "--km", f"{km:g}", "--seed", str(SEED),
                    "--format", "parquet"], check=True, env=env, stdout=subprocess.DEVNULL)
    synth_s = time.perf_counter() - t0
    profile = here / "net" / "profile.parquet"
    cmd = [TRACKDEG, "run", str(profile), str(here / "net" / "operations.csv"), "--db",
           f"sqlite:///{here / 'store.db'}", "--out", str(here / "out"), "--jobs", str(jobs), "--json"]
    if not prefect:
        cmd.append("--no-prefect")
    got = run_sampled(cmd, env, here)
    if got["rc"] != 0:
        raise SystemExit(f"{km:g} km: trackdeg run exited {got['rc']}:\n{got['stderr'][-3000:]}")
    result = json.loads(got["stdout"])
    timings = result.get("timings_s", {})
    n = int(result.get("n_evaluations", 0))
    return {"km": km, "evaluations": n, "synth_s": synth_s,
            **{k: timings.get(k) for k in ("map_s", "harmonics_s", "solve_s", "store_s", "recordings_s", "total_s")},
            "wall_s": got["wall_s"], "evaluations_per_s": n / timings["solve_s"] if timings.get("solve_s") else None,
            "peak_rss_MiB": got["rss"] / MIB, "peak_pss_MiB": got["pss"] / MIB,
            "largest_MiB": got["one"] / MIB, "largest_cmd": got["one_cmd"], "run_process_MiB": got["root"] / MIB}


def show(rows: list[dict[str, Any]]) -> None:
    cols = ["km", "evaluations", "map_s", "harmonics_s", "solve_s", "store_s", "recordings_s", "total_s", "wall_s",
            "evaluations_per_s", "peak_rss_MiB", "peak_pss_MiB", "largest_MiB", "run_process_MiB"]
    print(" | ".join(cols))
    for r in rows:
        print(" | ".join("" if r.get(c) is None else (f"{r[c]:.1f}" if isinstance(r[c], float) else str(r[c]))
                         for c in cols))
    for r in rows:
        print(f"  {r['km']:g} km largest process: {r['largest_MiB']:.0f} MiB ({r['largest_cmd']})")
    if len(rows) >= 2:
        first, last = rows[0], rows[-1]
        print(f"time ratio {first['km']:g} -> {last['km']:g} km: {last['total_s'] / first['total_s']:.2f} "
              f"(length ratio {last['km'] / first['km']:.0f})")
        print(f"peak memory ratio (PSS of the tree) {last['km']:g} / {first['km']:g} km: "
              f"{last['peak_pss_MiB'] / first['peak_pss_MiB']:.2f}; "
              f"RSS {last['peak_rss_MiB'] / first['peak_rss_MiB']:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--km", type=float, action="append", required=True, help="network length(s) [km]")
    parser.add_argument("--no-prefect", action="store_true", help="the plain pipeline (trackdeg run --no-prefect)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, help="write the figures here")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="trackdeg-scale-") as tmp:
        for km in args.km:
            row = case(km, Path(tmp), prefect=not args.no_prefect, jobs=args.jobs)
            rows.append(row)
            print(json.dumps(row), flush=True)
    show(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))


if __name__ == "__main__":
    main()
