"""Memory of the recording writers against the number of evaluations (issue 17): does writing a
run's MCAP / Rerun file grow with the network?

    .venv/bin/python benchmarks/bench_recordings_memory.py [--n 2000 --n 8000]

One real evaluation (the sample network's first job, solved once) is copied N times under
distinct hotspot keys into a :class:`~trackdeg.pipeline.spill.Spill` (as a spilled run hands
them to the writers), then each writer runs in a fresh process of its own; printed: the
process's RSS before the write and its peak during it (VmHWM, reset just before the write),
the growth per evaluation [kB] between the two N, and the wall time. ``rerun`` is the default
writer (files of at most ``RRD_PART_EVALUATIONS`` evaluations, each with its RRD footer: a
manifest of every chunk, which ``rerun rrd verify`` requires); ``rerun-one-file`` is the same
recording in one file (the writer before the parts), ``rerun-no-footer`` one file without the
footer, to show where the growth is.
"""

from __future__ import annotations

import argparse
import contextlib
import pickle
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from datetime import UTC, datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def make_spill(n: int, folder: Path) -> Path:
    """A pickled (spill, hotspot ids, tracks, summary) of ``n`` copies of one evaluation."""
    from trackdeg.io.recordings import RunSummary
    from trackdeg.pipeline import jobs, steps
    from trackdeg.pipeline.recording_inputs import TrackRecords
    from trackdeg.pipeline.spill import Spill

    mapped = steps.load_and_map(REPO / "data" / "sample" / "profile.csv", REPO / "data" / "sample" / "operations.csv")
    base = steps.evaluate_job(next(jobs.iter_evaluation_jobs(mapped)))
    spill: Spill = Spill(folder, "evaluations")
    ids = {}
    for i in range(n):
        key = f"{base.section_key}-{i}"
        ids[key] = i + 1
        spill.append(replace(base, section_key=key, first_sleeper=base.first_sleeper + 10 * i,
                             last_sleeper=base.last_sleeper + 10 * i))
    spill.close()
    tracks = list(TrackRecords(mapped.profiles.values()))
    summary = RunSummary(run_id=1, run_key="b" * 64, created_at=datetime(2026, 12, 22, tzinfo=UTC),
                         n_tracks=len(tracks), n_hotspots=n, n_evaluations=n, top=[], timings={})
    path = folder / f"inputs-{n}.pickle"
    path.write_bytes(pickle.dumps((spill, ids, tracks, summary)))
    return path


def _hwm_kib() -> int:
    """VmHWM of this process [KiB] (the peak RSS since the last :func:`_reset_hwm`)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _reset_hwm() -> None:
    """Reset the peak RSS to the current RSS (Linux: ``5`` into ``/proc/self/clear_refs``), so
    that the write's own peak is measured, not the imports'."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")


def write_one(inputs: Path, writer: str, out: Path) -> None:
    """In this process: RSS before and peak RSS during one writer on the pickled inputs."""
    import rerun  # noqa: F401  (imported before the measurement, as in a run)

    from trackdeg.io import recordings as rec

    spill, ids, tracks, summary = pickle.loads(inputs.read_bytes())
    _reset_hwm()
    before = _hwm_kib()
    t0 = time.perf_counter()
    if writer == "mcap":
        rec.write_mcap(out / "x.mcap", summary, tracks, spill, ids)
    elif writer == "rerun":  # the default: parts of RRD_PART_EVALUATIONS evaluations
        rec.write_rrd(out / "x.rrd", summary, tracks, spill, ids)
    elif writer == "rerun-one-file":  # before issue 17's parts: one file whatever the run's size
        rec.write_rrd_parts(out / "x.rrd", summary, tracks, spill, ids, part_evaluations=10**12)
    else:  # rerun in one file without the footer: the same writer's stream, saved with write_footer=False
        import rerun as rr

        from trackdeg.io.recordings import rerun as writer_module

        real = rr.RecordingStream.save
        rr.RecordingStream.save = lambda self, path, **kw: real(self, path, **{**kw, "write_footer": False})  # type: ignore[method-assign]
        try:
            writer_module.write_rrd_parts(out / "x.rrd", summary, tracks, spill, ids, part_evaluations=10**12)
        finally:
            rr.RecordingStream.save = real  # type: ignore[method-assign]
    wall = time.perf_counter() - t0
    after = _hwm_kib()
    print(f"{before} {after} {wall:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, action="append", help="evaluations per file (default 2000 and 8000)")
    parser.add_argument("--single", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.single:
        write_one(Path(args.single[0]), args.single[1], Path(args.single[2]))
        return
    ns = sorted(args.n or [2000, 8000])
    with tempfile.TemporaryDirectory(prefix="trackdeg-recmem-") as tmp:
        folder = Path(tmp)
        inputs = {n: make_spill(n, folder) for n in ns}
        print("writer | evaluations | RSS before [MiB] | peak RSS while writing [MiB] | wall [s]")
        peaks: dict[str, dict[int, float]] = {}
        for writer in ("mcap", "rerun", "rerun-one-file", "rerun-no-footer"):
            for n in ns:
                out = folder / f"{writer}-{n}"
                out.mkdir()
                got = subprocess.run([sys.executable, __file__, "--single", str(inputs[n]), writer, str(out)],
                                     check=True, capture_output=True, text=True).stdout.split()
                before, after, wall = int(got[0]) / 1024, int(got[1]) / 1024, float(got[2])
                peaks.setdefault(writer, {})[n] = after
                print(f"{writer} | {n} | {before:.0f} | {after:.0f} | {wall:.1f}", flush=True)
        if len(ns) >= 2:
            lo, hi = ns[0], ns[-1]
            for writer, by_n in peaks.items():
                per = (by_n[hi] - by_n[lo]) * 1024 / (hi - lo)
                print(f"{writer}: +{per:.1f} kB of peak RSS per evaluation ({lo} -> {hi})")


if __name__ == "__main__":
    main()
