"""A cache that is exact (issue 13, item 2): the evaluate tasks' cache key covers everything that
reaches the stored rows, so a re-surveyed line (every chainage + 1000 m) run with a warm cache
stores exactly what a cold run stores."""

from __future__ import annotations

import csv
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from trackdeg.pipeline import jobs as run_jobs
from trackdeg.pipeline import orchestrator, steps

# Prefect's default 20 s for the temporary server's first start times out on a busy machine
# (read when prefect is first imported, after collection).
os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "data" / "sample"
SHIFT_M = 1000.0

#: Columns that differ between two runs of the same inputs by nature (when and how long).
VOLATILE = {"runs": {"timings", "started_at", "finished_at", "written_at", "write_s", "label"}}


def shifted_profile(source: Path, target: Path, shift_m: float) -> Path:
    """``source`` with every chainage + ``shift_m`` (a re-surveyed line: same sleepers, same
    stiffness, new chainages)."""
    with source.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows
    assert "chainage_m" in rows[0]
    with target.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({**row, "chainage_m": repr(float(row["chainage_m"]) + shift_m)})
    return target


def store_dump(url: str) -> dict[str, list[tuple[Any, ...]]]:
    """Every row of every table of the store (by primary key), without :data:`VOLATILE` columns."""
    import sqlalchemy as sa

    from trackdeg.store.models import Base

    engine = sa.create_engine(url)
    dump: dict[str, list[tuple[Any, ...]]] = {}
    try:
        with engine.connect() as conn:
            for table in Base.metadata.sorted_tables:
                cols = [c for c in table.columns if c.name not in VOLATILE.get(table.name, set())]
                order = list(table.primary_key.columns) or cols
                dump[table.name] = [tuple(r) for r in conn.execute(sa.select(*cols).order_by(*order))]
    finally:
        engine.dispose()
    return dump


def test_key_covers_positions_sleepers_and_everything_else() -> None:
    mapped = steps.load_and_map(SAMPLE / "profile.csv", SAMPLE / "operations.csv")
    section, traffic, _ = run_jobs.evaluation_jobs(mapped)[0]
    key = steps.evaluation_cache_key(section, traffic)
    h = section.hotspot
    changed = {
        "chainage": replace(section, hotspot=replace(h, chainage=h.chainage + SHIFT_M,
                                                     chainage_end=h.chainage_end + SHIFT_M)),
        "chainage_end": replace(section, hotspot=replace(h, chainage_end=np.nextafter(h.chainage_end, np.inf))),
        "sleepers": replace(section, hotspot=replace(h, first_sleeper=h.first_sleeper + 1,
                                                     last_sleeper=h.last_sleeper + 1)),
        "line": replace(section, hotspot=replace(h, line_id=h.line_id + "x")),
        "direction": replace(section, direction="down" if section.direction == "up" else "up"),
        "n1": replace(section, n1=section.n1 + 1),
        "spacing": replace(section, track=replace(section.track, sleeper_spacing=section.track.sleeper_spacing * 1.01)),
    }
    keys = {name: steps.evaluation_cache_key(s, traffic) for name, s in changed.items()}
    assert key not in keys.values()
    assert len(set(keys.values())) == len(keys)
    assert steps.evaluation_cache_key(section, replace(traffic, axles_per_day=traffic.axles_per_day + 1)) != key
    assert steps.evaluation_cache_key(section, replace(traffic, name=traffic.name + "x")) != key
    # equal content, equal key (a copy, as another process builds it)
    assert steps.evaluation_cache_key(replace(section), replace(traffic)) == key


def test_canonical_form_is_exact_and_refuses_what_it_cannot_render() -> None:
    assert steps.canonical(0.1) != steps.canonical(0.1 + 2 ** -56)
    assert steps.canonical(0.0) != steps.canonical(-0.0)
    assert steps.canonical(1) != steps.canonical(1.0) != steps.canonical(True)
    a = np.arange(2000, dtype=float)
    b = a.copy()
    b[1500] += 1e-9  # numpy's repr would summarise both arrays the same way
    assert steps.canonical(a) != steps.canonical(b)
    assert steps.canonical((1, "a")) == steps.canonical([1, "a"])
    with pytest.raises(TypeError, match="no canonical form for set"):
        steps.canonical({1, 2})


def test_shifted_resurvey_with_a_warm_cache_stores_what_a_cold_run_stores(tmp_path: Path) -> None:
    from prefect.settings import PREFECT_LOCAL_STORAGE_PATH, temporary_settings

    from trackdeg.orchestration.flow import rank_network

    cache = tmp_path / "cache"
    shifted = shifted_profile(SAMPLE / "profile.csv", tmp_path / "profile.csv", SHIFT_M)
    ops = str(SAMPLE / "operations.csv")
    with temporary_settings(updates={PREFECT_LOCAL_STORAGE_PATH: cache}):
        first = rank_network(str(SAMPLE / "profile.csv"), ops, db_url=f"sqlite:///{tmp_path / 'first.db'}",
                             recordings=False)
        warm = len(list(cache.iterdir()))
        assert warm > 0
        # the cache works: the same files again solve nothing new (every batch from the cache)
        again = rank_network(str(SAMPLE / "profile.csv"), ops, db_url=f"sqlite:///{tmp_path / 'again.db'}",
                             recordings=False)
        assert len(list(cache.iterdir())) == warm
        assert store_dump(f"sqlite:///{tmp_path / 'first.db'}") == store_dump(f"sqlite:///{tmp_path / 'again.db'}")
        # the re-survey with the warm cache
        resurvey = rank_network(str(shifted), ops, db_url=f"sqlite:///{tmp_path / 'warm.db'}", recordings=False)
    assert first.n_evaluations == again.n_evaluations == resurvey.n_evaluations == 30
    # a cold run of the re-survey: the plain pipeline, no cache at all
    cold_url = f"sqlite:///{tmp_path / 'cold.db'}"
    orchestrator.evaluate_network(shifted, ops, cold_url, tmp_path / "out", recordings=False)
    warm_dump, cold_dump = store_dump(f"sqlite:///{tmp_path / 'warm.db'}"), store_dump(cold_url)
    assert warm_dump.keys() == cold_dump.keys()
    for table in cold_dump:
        assert warm_dump[table] == cold_dump[table], table
    # and the shift is there: every stored MDD chainage and profile chainage moved by 1000 m
    from trackdeg.store import evaluations

    old = evaluations(f"sqlite:///{tmp_path / 'first.db'}", with_profiles=True)
    new = evaluations(f"sqlite:///{tmp_path / 'warm.db'}", with_profiles=True)
    np.testing.assert_allclose(new["mdd_chainage_m"], old["mdd_chainage_m"] + SHIFT_M, rtol=0, atol=1e-6)
    for a, b in zip(old["profile_chainage_m"], new["profile_chainage_m"], strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a) + SHIFT_M, rtol=0, atol=1e-6)
    assert list(new["mdd_J"]) == list(old["mdd_J"])  # the physics is the same


def test_where_a_solve_runs_does_not_change_its_result() -> None:
    """Serial (this process, whatever its BLAS threads) and worker processes give bit-equal
    evaluations: the error estimate, a difference of nearly equal energies, would otherwise
    differ in its 12th digit between a warm and a cold run."""
    from threadpoolctl import threadpool_limits

    mapped = steps.load_and_map(SAMPLE / "profile.csv", SAMPLE / "operations.csv")
    jobs = run_jobs.evaluation_jobs(mapped)[:4]
    with threadpool_limits(2):  # as a caller's process may be
        serial = steps.solve_all(jobs, n_jobs=1)
    pooled = steps.solve_all(jobs, n_jobs=2)
    for a, b in zip(serial, pooled, strict=True):
        assert a.error_estimate == b.error_estimate
        assert np.array_equal(a.energy_J, b.energy_J)
        assert np.array_equal(a.contact_force_N, b.contact_force_N)
