"""Solver benchmarks (issues 2 and 6, targets 1-3). Prints the figures; asserts nothing.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_solver.py [--repeat 7] [--skip-sweep]
        [--allocator tuned|default]

1. one nominal hotspot (N1=7, N2=1, N3=25, 300 km/h, nh=1): one pass
   (:func:`trackdeg.core.solve_pass`) of the structured method vs ``method="dense"`` side by
   side in this run, their runs interleaved (CPU time of one core, best of --repeat structured
   and --repeat/3 dense runs, caches cleared before every solve), and their agreement; and the
   checked solve a user gets (``solve`` with ``harmonics=1``: the pass, its truncation check at
   nh = 2 and the uniform-track proxy, the period check);
2. ``trackdeg sweep`` over 10-300 km/h in 5 km/h steps (59 speeds), wall time of the whole
   command including start-up, --jobs 1 and 2;
3. a ``measured``-mode period of 60 supports, every one different;
plus the automatically chosen settings (N1/N3 and nh) of the nominal case at 100/300 km/h.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from trackdeg.core import SolverSettings, calibrate_section_lengths, clear_caches, solve, solve_pass  # noqa: E402
from trackdeg.core.params import NOMINAL_SUPPORT, RAIL_PROFILES, Track, Wheel, hotspot_track  # noqa: E402
from trackdeg.errors import ConvergenceWarning  # noqa: E402
from trackdeg.pipeline.executors import allocator_settings, tune_allocator  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RAIL = RAIL_PROFILES["54E1"]
WHEEL = Wheel()


def best_cpu(fn, repeat: int) -> float:  # noqa: ANN001
    """Best CPU time [s] of ``fn()`` over ``repeat`` runs (caches cleared before each)."""
    times = []
    for _ in range(repeat):
        clear_caches()
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def _interleaved(fns: dict[str, object], repeat: int, every: dict[str, int]) -> dict[str, float]:
    """Best CPU time [s] of each ``fns[name]()``, the runs interleaved round by round (name runs
    in every ``every[name]``-th round), so that a drift of the machine's speed hits all alike."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for i in range(repeat):
        for name, fn in fns.items():
            if i % every.get(name, 1) == 0:
                clear_caches()
                t0 = time.process_time()
                fn()  # type: ignore[operator]
                times[name].append(time.process_time() - t0)
    return {name: min(t) for name, t in times.items()}


def target1(repeat: int) -> dict:
    track = hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25], 7, 25)
    v = 300 / 3.6
    settings = {
        "fast": SolverSettings(harmonics=1),
        "dense": SolverSettings(harmonics=1, method="dense"),
    }
    solve_pass(track, WHEEL, v, 1, settings["fast"])  # warm imports
    fns = {name: (lambda s=s: solve_pass(track, WHEEL, v, 1, s)) for name, s in settings.items()}
    fns["checked"] = lambda: solve(track, WHEEL, v, SolverSettings(harmonics=1))
    fns["checked_nohist"] = lambda: solve(track, WHEEL, v, SolverSettings(harmonics=1, histories=False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # N3 = 25 is short at 300 km/h (the period part)
        best = _interleaved(fns, repeat, {"dense": 3})
    a = solve_pass(track, WHEEL, v, 1, settings["fast"])
    b = solve_pass(track, WHEEL, v, 1, settings["dense"])
    agree = float(np.max(np.abs(a.energy - b.energy) / b.energy))
    return {
        "structured_ms": 1e3 * best["fast"],
        "dense_ms": 1e3 * best["dense"],
        "speedup": best["dense"] / best["fast"],
        "checked_ms": 1e3 * best["checked"],
        "checked_without_histories_ms": 1e3 * best["checked_nohist"],
        "max_rel_difference": agree,
        "frequency_nodes": int(a.quad_energy.omega.size),
    }


def target2() -> dict:
    case = ROOT / "data" / "cases" / "nominal_r025_300_nh1.json"
    exe = str(Path(sys.executable).with_name("trackdeg"))
    out = {}
    for jobs in (1, 2):
        t0 = time.perf_counter()
        res = subprocess.run([exe, "sweep", str(case), "--speeds", "10:300:5", "--jobs", str(jobs), "--json"],
                             capture_output=True, text=True, check=True)
        out[f"jobs{jobs}_wall_s"] = time.perf_counter() - t0
        out["speeds"] = len(json.loads(res.stdout)["speed_kmh"])
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import trackdeg.cli.app"], check=True)
    out["startup_s"] = time.perf_counter() - t0
    return out


def target3(repeat: int) -> dict:
    rng = np.random.default_rng(7)
    supports = tuple(NOMINAL_SUPPORT.with_ballast_ratio(float(r)) for r in rng.lognormal(0.0, 0.2, 60))
    track = Track(RAIL, 0.6, supports, NOMINAL_SUPPORT, tuple(range(60)))
    out = {}
    for kmh in (100, 300):
        s = SolverSettings(harmonics=1)
        solve_pass(track, WHEEL, kmh / 3.6, 1, s)
        out[f"{kmh}kmh_s"] = best_cpu(lambda kmh=kmh, s=s: solve_pass(track, WHEEL, kmh / 3.6, 1, s),
                                      max(1, repeat // 2))
    return out


def auto_settings() -> dict:
    out = {}
    for kmh in (100, 300):
        n1, n3 = calibrate_section_lengths(RAIL, NOMINAL_SUPPORT, [0.25], WHEEL, kmh / 3.6, sleeper_spacing=0.6)
        t0 = time.perf_counter()
        r = solve(hotspot_track(RAIL, NOMINAL_SUPPORT, [0.25], n1, n3), WHEEL, kmh / 3.6, SolverSettings())
        out[f"{kmh}kmh"] = {
            "n1": n1, "n3": n3, "sleeper_harmonics": r.settings["sleeper_harmonics"],
            "harmonics_nt": r.settings["harmonics_nt"], "error_estimate": r.error_estimate,
            "wall_s_auto_harmonics": time.perf_counter() - t0,
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--skip-sweep", action="store_true")
    ap.add_argument("--allocator", choices=["tuned", "default"], default="tuned",
                    help="glibc malloc thresholds: trackdeg.pipeline.executors.tune_allocator (as the CLI and the "
                         "solver's worker processes) or the C library's defaults")
    args = ap.parse_args()
    if args.allocator == "tuned":
        tune_allocator()
    print(f"machine: {platform.machine()} {os.cpu_count()} cores, python {platform.python_version()}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, allocator {args.allocator} "
          f"{allocator_settings() or ''}")
    t1 = target1(args.repeat)
    print(f"[1] nominal hotspot 300 km/h nh=1, one pass: structured {t1['structured_ms']:.1f} ms CPU, dense "
          f"{t1['dense_ms']:.0f} ms, speed-up {t1['speedup']:.0f}x, max rel difference "
          f"{t1['max_rel_difference']:.1e}, {t1['frequency_nodes']} frequency nodes   (target <= 20 ms, >= 50x); "
          f"the checked solve (pass + truncation check + proxy + period check) {t1['checked_ms']:.1f} ms "
          f"({t1['checked_without_histories_ms']:.1f} ms without histories)")
    if not args.skip_sweep:
        with tempfile.TemporaryDirectory():
            t2 = target2()
        print(f"[2] sweep 10:300:5 ({t2['speeds']} speeds) wall incl. start-up: --jobs 1 {t2['jobs1_wall_s']:.2f} s, "
              f"--jobs 2 {t2['jobs2_wall_s']:.2f} s; bare start-up {t2['startup_s']:.2f} s   (target <= 2 s)")
    t3 = target3(args.repeat)
    print(f"[3] measured period, 60 different supports, one pass at nh=1: {t3['100kmh_s'] * 1e3:.0f} ms at 100 km/h, "
          f"{t3['300kmh_s'] * 1e3:.0f} ms at 300 km/h CPU   (target <= 200 ms)")
    for k, v in auto_settings().items():
        print(f"[auto] nominal r=0.25 at {k}: N1={v['n1']} N3={v['n3']} nh={v['sleeper_harmonics']} "
              f"(Nt={v['harmonics_nt']}), error estimate {v['error_estimate']:.2%}, "
              f"{v['wall_s_auto_harmonics']:.2f} s with automatic harmonics")


if __name__ == "__main__":
    main()
