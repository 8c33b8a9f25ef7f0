"""Write throughput of the hotspot store: evaluations per second into SQLite and PostgreSQL.

Each run written is a synthetic network (:func:`trackdeg.testing.store_runs.synthetic_run`):
``--lines`` x 2 tracks x ``--hotspots`` hotspots x 3 traffic classes, each evaluation with its
per-support profile of N1 + N2 + N3 (about 25) supports, each track with a 1500-sleeper
stiffness profile (``--sleepers``). Timed: :func:`trackdeg.store.write_run` only (one transaction per run,
schema check included); input generation is not timed. The first write (which creates the
schema) is reported apart.

PostgreSQL: the server of ``TRACKDEG_TEST_PG_URL`` (via :class:`trackdeg.io.settings.Settings`);
a temporary database is created there and dropped afterwards. Without it, SQLite only.

    .venv/bin/python benchmarks/bench_store.py [--runs 5] [--lines 4] [--hotspots 25] [--sleepers 1500]
    # a 1,000 km network in one run: 1.68 M sleepers, 3200 hotspots, 9600 evaluations
    .venv/bin/python benchmarks/bench_store.py --runs 2 --lines 20 --hotspots 80 --sleepers 42000
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import sqlalchemy as sa

from trackdeg.io.settings import get_settings, mask_url
from trackdeg.store import upgrade, write_run
from trackdeg.testing.store_runs import SyntheticRun, synthetic_run


@contextmanager
def _sqlite() -> Iterator[str]:
    with tempfile.TemporaryDirectory(prefix="bench-store-") as folder:
        yield f"sqlite:///{Path(folder) / 'bench.db'}"


@contextmanager
def _postgres(admin_url: str) -> Iterator[str]:
    name = f"trackdeg_bench_{uuid.uuid4().hex[:8]}"
    admin = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT", poolclass=sa.pool.NullPool)
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    try:
        yield sa.make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()


def _bench(url: str, runs: list[SyntheticRun]) -> dict[str, float]:
    t0 = time.perf_counter()
    upgrade(url)
    migrate_s = time.perf_counter() - t0
    times = []
    for data in runs:
        t0 = time.perf_counter()
        outcome = write_run(url, data.run, data.tracks, data.hotspots, data.evaluations)
        times.append(time.perf_counter() - t0)
        assert outcome.created
    t0 = time.perf_counter()
    again = write_run(url, runs[0].run, runs[0].tracks, runs[0].hotspots, runs[0].evaluations)
    idempotent_s = time.perf_counter() - t0
    assert not again.created
    n_eval = sum(len(d.evaluations) for d in runs)
    return {
        "migrate_s": migrate_s,
        "median_run_s": statistics.median(times),
        "evaluations_per_s": n_eval / sum(times),
        "idempotent_rewrite_s": idempotent_s,
    }


def main() -> None:
    """Run the benchmark and print one line per database."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="runs written per database")
    parser.add_argument("--lines", type=int, default=4, help="lines per run (2 tracks each)")
    parser.add_argument("--hotspots", type=int, default=25, help="hotspots per track")
    parser.add_argument("--sleepers", type=int, default=1500, help="sleepers per track")
    args = parser.parse_args()

    runs = [
        synthetic_run(
            seed=s,
            lines=args.lines,
            tracks_per_line=2,
            hotspots_per_track=args.hotspots,
            sleepers_per_track=args.sleepers,
        )
        for s in range(args.runs)
    ]
    per_run = len(runs[0].evaluations)
    n_support = len(runs[0].evaluations[0].sleepers)
    print(
        f"{args.runs} runs x {per_run} evaluations ({len(runs[0].hotspots)} hotspots x 3 classes, "
        f"{n_support} supports per profile, {2 * args.lines * args.sleepers} sleepers)"
    )
    targets: list[tuple[str, object]] = [("sqlite", _sqlite())]
    pg = get_settings().test_pg_url
    if pg:
        targets.append(("postgresql", _postgres(pg)))
    else:
        print("postgresql: skipped (TRACKDEG_TEST_PG_URL unset)")
    for name, context in targets:
        with context as url:  # type: ignore[attr-defined]
            r = _bench(url, runs)
        print(
            f"{name:<10} {r['evaluations_per_s']:8.0f} evaluations/s  "
            f"(median {r['median_run_s'] * 1e3:6.1f} ms per {per_run}-evaluation run; "
            f"schema creation {r['migrate_s'] * 1e3:.0f} ms; idempotent re-write "
            f"{r['idempotent_rewrite_s'] * 1e3:.1f} ms)  [{mask_url(url)}]"
        )


if __name__ == "__main__":
    main()
