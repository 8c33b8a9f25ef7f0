"""Ingest throughput, peak memory and hotspot detection quality on synthetic networks.

    .venv/bin/python benchmarks/bench_ingest.py               # 1,000 km (~1.7 M rows)
    .venv/bin/python benchmarks/bench_ingest.py --km 6000     # ~10 M rows

1. writes a synthetic network of ``--km`` track-km (``trackdeg.testing.synthetic.write_network``);
2. in a fresh process each (so ``ru_maxrss`` is the phase's own peak): reads and validates the
   profile track by track (``iter_profile``), then the full mapping (ingest + baseline +
   detection + idealised sections, ``map_network`` with N1 = 7, N3 = 25); prints rows/s and
   the peak resident memory;
3. detection on ``--seeds`` networks of ``--recall-km`` km: recall of injected hotspots by
   severity (found = one detected hotspot covers all its sleepers; exact = same first and last
   sleeper) and the false-positive rate (detected hotspots touching no injected sleeper).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _child(phase: str, profile: str, operations: str) -> None:
    """Run one phase and print a JSON line with its figures (in a fresh process)."""
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB on Linux
    from trackdeg.io.problems import ProblemLog
    from trackdeg.io.readers import iter_profile
    from trackdeg.pipeline.mapping import map_network

    rss_import = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    if phase == "ingest":
        log = ProblemLog(profile)
        rows = sum(t.n_sleepers for t in iter_profile(profile, log=log))
        n_sections = 0
        assert log.ok, log.errors[:3]
    else:
        result = map_network(profile, operations, n1=7, n3=25)
        rows = result.n_rows
        n_sections = len(result.sections)
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"phase": phase, "rows": rows, "seconds": dt, "rows_per_s": rows / dt,
                      "peak_rss_MiB": peak / 1024, "rss_after_import_MiB": rss_import / 1024,
                      "rss_start_MiB": rss0 / 1024, "sections": n_sections}))


def _run_phase(phase: str, paths: dict[str, Path]) -> dict[str, float]:
    out = subprocess.run([sys.executable, __file__, "--child", phase, str(paths["profile"]),
                          str(paths["operations"])], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _detection(seeds: int, km: float) -> None:
    from trackdeg.io.readers import iter_profile
    from trackdeg.network.sections import analyse_track
    from trackdeg.testing.synthetic import write_network

    counts = {"severe": [0, 0, 0], "moderate": [0, 0, 0]}  # injected, found, exact
    fp = detections = sleepers = 0
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(seeds):
            paths = write_network(Path(tmp) / str(seed), km, seed)
            truth = json.loads(paths["truth"].read_text(encoding="utf-8"))
            found = {}
            for t in iter_profile(paths["profile"]):
                found[t.key] = analyse_track(t).hotspots
                sleepers += t.n_sleepers
            injected: dict[tuple[str, str], set[int]] = {}
            for h in truth["hotspots"]:
                s = set(range(h["first_sleeper"], h["last_sleeper"] + 1))
                injected.setdefault((h["line_id"], h["track"]), set()).update(s)
                c = counts["severe" if max(h["r"]) <= 0.5 else "moderate"]
                c[0] += 1
                hits = [d for d in found[(h["line_id"], h["track"])]
                        if s <= set(range(d.first_sleeper, d.last_sleeper + 1))]
                c[1] += bool(hits)
                c[2] += bool(hits) and (hits[0].first_sleeper, hits[0].last_sleeper) == (
                    h["first_sleeper"], h["last_sleeper"])
            for key, hs in found.items():
                for d in hs:
                    detections += 1
                    fp += not (set(range(d.first_sleeper, d.last_sleeper + 1)) & injected.get(key, set()))
    track_km = seeds * km
    for name, (n, f, e) in counts.items():
        label = "r <= 0.5" if name == "severe" else "0.5 < r <= 0.7"
        print(f"  recall {label:>15}: {f}/{n} = {f / max(n, 1):.1%} (exact sleepers {e}/{n})")
    print(f"  false positives: {fp}/{detections} detected hotspots = {fp / max(detections, 1):.2%}; "
          f"{fp / track_km:.3f} per track-km; {fp / sleepers:.2e} per sleeper "
          f"({seeds} seeds x {km:g} km)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--km", type=float, default=1000.0, help="track-km of the throughput network")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--seeds", type=int, default=10, help="networks for the detection figures")
    parser.add_argument("--recall-km", type=float, default=50.0, help="track-km per detection network")
    parser.add_argument("--child", nargs=3, metavar=("PHASE", "PROFILE", "OPERATIONS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(*args.child)
        return
    from trackdeg.testing.synthetic import write_network

    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        paths = write_network(tmp, args.km, args.seed)
        size = paths["profile"].stat().st_size
        print(f"synthetic network: {args.km:g} track-km, profile {size / 2**20:.0f} MiB, "
              f"written in {time.perf_counter() - t0:.1f} s")
        for phase in ("ingest", "map"):
            r = _run_phase(phase, paths)
            what = "read + validate" if phase == "ingest" else "read + validate + detect + sections"
            print(f"  {what:>36}: {r['rows']:,} rows in {r['seconds']:.1f} s = "
                  f"{r['rows_per_s']:,.0f} rows/s; peak RSS {r['peak_rss_MiB']:.0f} MiB "
                  f"({r['rss_after_import_MiB']:.0f} MiB after imports)"
                  + (f"; {r['sections']} sections" if phase == "map" else ""))
    if args.seeds > 0:
        print("detection:")
        _detection(args.seeds, args.recall_km)


if __name__ == "__main__":
    main()
