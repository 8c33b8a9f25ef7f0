"""The speed sweep a user gets by default, against the fixed-harmonic shortcut (issue 14, item 3).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_sweep.py [--repeat 3] [--speeds 10:300:5]

Runs ``trackdeg sweep data/cases/nominal_r025_300.json --speeds 10:300:5 --json`` (default,
automatic, truncation-checked settings) and the same case with ``"harmonics": 1``
(``data/cases/nominal_r025_300_nh1.json``, now also truncation-checked) as whole commands,
start-up included, their runs interleaved (so a drift of the machine hits both alike); prints
the wall times (best and median of --repeat) and the CPU times (user + system: what a shared
machine's load does not inflate), their ratios, the bare start-up, the harmonics the default
chose per speed and how many speeds each run left unconverged. Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CASES = {"default": ROOT / "data" / "cases" / "nominal_r025_300.json",
         "harmonics_1": ROOT / "data" / "cases" / "nominal_r025_300_nh1.json"}


def run(case: Path, speeds: str, jobs: int) -> tuple[float, float, dict]:
    """Wall time [s], CPU time (user + system of the command and its children) [s] of one whole
    ``trackdeg sweep`` command, and its JSON output."""
    exe = str(Path(sys.executable).with_name("trackdeg"))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS", "1")}
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    res = subprocess.run([exe, "sweep", str(case), "--speeds", speeds, "--jobs", str(jobs), "--json"],
                         capture_output=True, text=True, env=env, check=False)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if res.returncode not in (0, 3):  # 3: printed, some speed not converged
        raise SystemExit(f"trackdeg sweep failed ({res.returncode}): {res.stderr}")
    return wall, cpu, json.loads(res.stdout)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--speeds", default="10:300:5")
    ap.add_argument("--jobs", type=int, default=1)
    args = ap.parse_args()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', '1')}, --jobs {args.jobs}")
    walls: dict[str, list[float]] = {name: [] for name in CASES}
    cpus: dict[str, list[float]] = {name: [] for name in CASES}
    outs: dict[str, dict] = {}
    for _ in range(args.repeat):
        for name, case in CASES.items():
            wall, cpu, out = run(case, args.speeds, args.jobs)
            walls[name].append(wall)
            cpus[name].append(cpu)
            outs[name] = out
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import trackdeg.cli.app"], check=True)
    startup = time.perf_counter() - t0
    n = len(outs["default"]["speed_kmh"])
    for name in CASES:
        w = walls[name]
        out = outs[name]
        bad = sum(1 for c in out["converged"] if not c)
        print(f"{name:12s}: wall incl. start-up best {min(w):.2f} s, median {statistics.median(w):.2f} s over "
              f"{len(w)} runs ({n} speeds), CPU best {min(cpus[name]):.2f} s; {bad} not converged; largest "
              f"error estimate {max(out['error_estimate']):.3%}")
    ratio = min(walls["default"]) / min(walls["harmonics_1"])
    print(f"default / harmonics_1 CPU (best of each): {min(cpus['default']) / min(cpus['harmonics_1']):.2f}x")
    print(f"default / harmonics_1 (best of each): {ratio:.2f}x; bare start-up {startup:.2f} s   "
          "(target: default <= 2 s)")
    # what the shortcut cost before issue 14: one unchecked pass per speed (in-process, no start-up)
    from trackdeg.core import SolverSettings, solve_pass
    from trackdeg.io.case import load_case

    case = load_case(CASES["harmonics_1"])
    speeds = [v / 3.6 for v in outs["default"]["speed_kmh"]]
    t0 = time.process_time()
    for v in speeds:
        solve_pass(case.track, case.wheel, v, 1, SolverSettings())
    raw = time.process_time() - t0
    print(f"unchecked nh = 1 passes (the shortcut before issue 14, in-process, no start-up): CPU {raw:.2f} s")
    nh = outs["default"]["sleeper_harmonics"]
    spans: list[str] = []
    for v, h in zip(outs["default"]["speed_kmh"], nh, strict=True):
        if not spans or not spans[-1].endswith(f"nh={h}"):
            spans.append(f"{v:g} km/h: nh={h}")
    print("default harmonics along the sweep: " + ", ".join(spans))


if __name__ == "__main__":
    main()
