"""Wall time of the pipeline's checked harmonics against trackdeg 0.2's unchecked nh = 1.

    .venv/bin/python benchmarks/bench_harmonics.py [--km 20 --seed 5]

For the sample network (``data/sample``) and a synthetic one (``trackdeg synth --km 20 --seed
5``), serially on one BLAS thread, cold caches:

- *checked* (0.3): the map step's harmonic calibration (one automatic solve per group,
  :func:`trackdeg.pipeline.harmonics.calibrate_harmonics`) plus every evaluation at its group's nh,
  checked and refined (:func:`trackdeg.pipeline.steps.evaluate_job`);
- *0.2* (nh = 1, no check): what 0.2's pipeline paid per evaluation, one pass at nh = 1 and
  no truncation check (:func:`trackdeg.core.passes.solve_pass` called directly, with E_u; the
  §3.2 lengthening and the indicators left out, which only flatters 0.2).
- *one pass at the needed nh* (a lower bound of any checked scheme): per evaluation one pass
  at the nh its checked result used, no check, no calibration, nothing else — what an oracle
  that knew each section's nh would pay. checked / one-pass is what the checking costs;
  one-pass / 0.2 is what the accuracy itself costs (a pass's cost grows like nh^2-nh^3).

Prints the seconds of all three, the ratios, and how many 0.3 evaluations converged / were
refined / at which nh. The mapping itself (N1/N3) is the same for both and not timed.
"""

from __future__ import annotations

import argparse
import collections
import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from trackdeg.core import SolverSettings, clear_caches
from trackdeg.core.budget import node_budget
from trackdeg.core.passes import solve_pass
from trackdeg.network.harmonic_groups import harmonics_group_key, lengthened_section
from trackdeg.network.lengths import clear_network_lengths
from trackdeg.pipeline import steps
from trackdeg.pipeline.harmonics import clear_calibrations
from trackdeg.testing.synthetic import write_network

ROOT = Path(__file__).resolve().parents[1]


def bench(name: str, profile: Path, operations: Path) -> None:
    clear_caches()
    clear_network_lengths()
    mapped = steps.load_and_map(profile, operations)  # N1/N3 calibrated here (both variants use them)
    pairs = steps.pair_jobs(mapped.sections, mapped.network.operations)
    clear_caches()
    clear_calibrations()  # the map step calibrated them already: measure a fresh calibration
    t0 = time.perf_counter()
    groups = steps.calibrate_harmonics(pairs)
    t1 = time.perf_counter()
    jobs = [(s, t, groups[k]) for (s, t), k in zip(pairs, (harmonics_group_key(s, t) for s, t in pairs),
                                                      strict=True)]
    out = [steps.evaluate_job(j) for j in jobs]
    t2 = time.perf_counter()
    clear_caches()
    old = SolverSettings(harmonics=1)
    t3 = time.perf_counter()
    for s, t in pairs:
        solve_pass(s.track, t.wheel, t.speed, 1, old, with_uniform=True,
                   max_panels=node_budget(s.track, 1, old.method))
    t4 = time.perf_counter()
    clear_caches()
    t5 = time.perf_counter()
    for (s, t), e in zip(pairs, out, strict=True):
        needed = SolverSettings(harmonics=e.sleeper_harmonics)
        track = s.track
        if len(e.energy_J) != track.n_supports:  # the evaluation solved the period lengthened for its class
            longer = lengthened_section(s, t)
            if longer is None or longer.track.n_supports != len(e.energy_J):
                raise RuntimeError(f"{s.key}: cannot rebuild the period its evaluation solved")
            track = longer.track
        solve_pass(track, t.wheel, t.speed, e.sleeper_harmonics, needed, with_uniform=True,
                   max_panels=node_budget(track, e.sleeper_harmonics, needed.method))
    oracle = time.perf_counter() - t5
    refined = sum(e.sleeper_harmonics != j[2].harmonics for e, j in zip(out, jobs, strict=True))
    nh = collections.Counter(e.sleeper_harmonics for e in out)
    checked, legacy = t2 - t0, t4 - t3
    print(f"{name}: {len(pairs)} evaluations in {len(groups)} groups; checked {checked:.3f} s "
          f"(calibration {t1 - t0:.3f} s + solves {t2 - t1:.3f} s), 0.2 nh=1 unchecked {legacy:.3f} s, "
          f"ratio {checked / legacy:.3f}; one pass per evaluation at its needed nh {oracle:.3f} s "
          f"(checked / one-pass {checked / oracle:.2f}, "
          f"one-pass / nh=1 {oracle / legacy:.2f}); converged {sum(e.converged for e in out)}/{len(out)}, "
          f"refined {refined}, nh {dict(sorted(nh.items()))}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--km", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    with threadpool_limits(1):
        bench("sample", ROOT / "data" / "sample" / "profile.csv", ROOT / "data" / "sample" / "operations.csv")
        with tempfile.TemporaryDirectory() as tmp:
            net = write_network(Path(tmp), args.km, args.seed)
            bench(f"synthetic {args.km:g} km seed {args.seed}", net["profile"], net["operations"])


if __name__ == "__main__":
    main()
