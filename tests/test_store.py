"""The hotspot store: the same tests on SQLite (a temporary file) and on PostgreSQL (a fresh
schema per test in the session database of ``pg_url``).

Inputs come from :mod:`trackdeg.testing.store_runs` (plausible shapes and magnitudes, no solver).
"""

from __future__ import annotations

import dataclasses
import json
import threading
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
import sqlalchemy as sa
from typer.testing import CliRunner

from trackdeg.cli.app import app
from trackdeg.errors import StoreQueryError
from trackdeg.store import (
    HOTSPOT_RANKING_COLUMNS,
    NETWORK_RANKING_COLUMNS,
    RunInput,
    RunNotFoundError,
    StoreInputError,
    StoreSchemaError,
    downgrade,
    evaluations,
    head_revision,
    hotspots,
    network_hotspots,
    runs,
    upgrade,
    write_run,
)
from trackdeg.store import write as store_write
from trackdeg.store.models import Base
from trackdeg.testing.store_runs import SyntheticRun, synthetic_run
from trackdeg.units import DAYS_PER_YEAR

#: The columns of the view that are a contract (names exactly as here).
CONTRACT_COLUMNS = (
    "run_id",
    "rank",
    "line_id",
    "track",
    "chainage_m",
    "first_sleeper",
    "last_sleeper",
    "n_degraded",
    "min_r",
    "baseline_stiffness_MN_per_m",
    "worst_traffic",
    "mdd_J",
    "score_J_per_year",
)
TABLES = ("runs", "tracks", "hotspots", "evaluations", "evaluation_profiles", "rankings")

runner = CliRunner()


@pytest.fixture(params=["sqlite", pytest.param("postgresql", marks=pytest.mark.postgres)])
def store_url(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[str]:
    """An empty store: a new SQLite file, or a new PostgreSQL schema (dropped afterwards)."""
    if request.param == "sqlite":
        yield f"sqlite:///{tmp_path / 'store.db'}"
        return
    pg_url: str = request.getfixturevalue("pg_url")
    schema = f"t_{uuid.uuid4().hex[:12]}"
    admin = sa.create_engine(pg_url, poolclass=sa.pool.NullPool)
    with admin.begin() as conn:
        conn.execute(sa.text(f'CREATE SCHEMA "{schema}"'))
    url = sa.make_url(pg_url).update_query_dict({"options": f"-csearch_path={schema}"})
    try:
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.begin() as conn:
            conn.execute(sa.text(f'DROP SCHEMA "{schema}" CASCADE'))
        admin.dispose()


def _write(url: str, data: SyntheticRun) -> Any:
    return write_run(url, data.run, data.tracks, data.hotspots, data.evaluations)


def _counts(url: str) -> dict[str, int]:
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            return {t: conn.execute(sa.text(f"SELECT COUNT(*) FROM {t}")).scalar_one() for t in TABLES}
    finally:
        engine.dispose()


def _query(url: str, sql: str) -> list[tuple[Any, ...]]:
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            return [tuple(row) for row in conn.execute(sa.text(sql))]
    finally:
        engine.dispose()


@pytest.fixture(scope="module")
def small() -> SyntheticRun:
    """2 lines x 2 tracks x 3 hotspots x 3 traffic classes = 36 evaluations."""
    return synthetic_run(seed=1, sleepers_per_track=400)


# --- round trip -------------------------------------------------------------------------


def test_round_trip_write_view_cli_json(store_url: str, small: SyntheticRun) -> None:
    outcome = _write(store_url, small)
    assert outcome.created
    assert outcome.run_key == small.run.run_key

    frame = hotspots(store_url)
    assert tuple(frame.columns) == HOTSPOT_RANKING_COLUMNS
    assert list(frame["rank"]) == list(range(1, len(small.hotspots) + 1))
    assert (frame["run_id"] == outcome.run_id).all()
    assert frame["score_J_per_year"].is_monotonic_decreasing

    # every hotspot's stored fields come back unchanged
    by_key = {h.key: h for h in small.hotspots}
    for row in frame.itertuples(index=False):
        h = by_key[row.hotspot_key]
        assert (row.line_id, row.track) == (h.line_id, h.track)
        assert (row.first_sleeper, row.last_sleeper) == (h.first_sleeper, h.last_sleeper)
        assert row.n_degraded == h.n2 == len(h.r_values)
        assert row.min_r == pytest.approx(min(h.r_values), rel=1e-15)
        assert row.chainage_m == pytest.approx(h.chainage_m, rel=1e-15)

    result = runner.invoke(app, ["hotspots", "--db", store_url, "--json"])
    assert result.exit_code == 0, result.output
    records = json.loads(result.stdout)
    assert [r["hotspot_key"] for r in records] == list(frame["hotspot_key"])
    assert set(CONTRACT_COLUMNS) <= set(records[0])
    assert records[0]["score_J_per_year"] == pytest.approx(frame["score_J_per_year"].iloc[0], rel=1e-12)


def test_filters_top_line_and_run(store_url: str, small: SyntheticRun) -> None:
    first = _write(store_url, small)
    second = _write(store_url, synthetic_run(seed=2, sleepers_per_track=400))
    assert hotspots(store_url)["run_id"].unique().tolist() == [second.run_id]  # latest by default
    older = hotspots(store_url, run=first.run_id)
    assert older["run_id"].unique().tolist() == [first.run_id]
    assert hotspots(store_url, run=first.run_key[:8])["hotspot_key"].tolist() == older["hotspot_key"].tolist()
    top = hotspots(store_url, run=first.run_id, top=4)
    assert top["rank"].tolist() == [1, 2, 3, 4]
    line = hotspots(store_url, run=first.run_id, line="L002")
    assert set(line["line_id"]) == {"L002"}
    assert line["rank_in_line"].tolist() == list(range(1, len(line) + 1))
    assert line["rank"].is_monotonic_increasing
    csv = runner.invoke(app, ["hotspots", "--db", store_url, "--run", str(first.run_id), "--top", "2", "--csv"])
    assert csv.exit_code == 0, csv.output
    assert csv.stdout.splitlines()[0].split(",") == [*HOTSPOT_RANKING_COLUMNS, "trend"]
    assert len(csv.stdout.splitlines()) == 3
    with pytest.raises(RunNotFoundError, match="recent run ids"):
        hotspots(store_url, run=9999)
    with pytest.raises(StoreQueryError, match="top must be >= 1"):
        hotspots(store_url, top=0)
    with pytest.raises(StoreQueryError, match="top must be >= 1"):
        network_hotspots(store_url, top=0)


def test_view_contract_in_plain_sql(store_url: str, small: SyntheticRun) -> None:
    _write(store_url, small)
    sql = (
        "SELECT run_id, rank, line_id, track, chainage_m, first_sleeper, last_sleeper, n_degraded, "
        'min_r, "baseline_stiffness_MN_per_m", worst_traffic, "mdd_J", "score_J_per_year" '
        'FROM hotspot_ranking ORDER BY "score_J_per_year" DESC LIMIT 10'
    )
    engine = sa.create_engine(store_url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            result = conn.execute(sa.text(sql))
            assert tuple(result.keys()) == CONTRACT_COLUMNS
            rows = result.all()
    finally:
        engine.dispose()
    assert [r.rank for r in rows] == list(range(1, 11))


def test_stored_score_equals_sql_sum(store_url: str, small: SyntheticRun) -> None:
    """The score in the view equals Sum MDD x axles/day x 365 recomputed in SQL from the rows."""
    _write(store_url, small)
    sql = f'SELECT hotspot_id, SUM("mdd_J" * axles_per_day * {DAYS_PER_YEAR}) FROM evaluations GROUP BY hotspot_id'
    recomputed: dict[int, float] = {int(r[0]): float(r[1]) for r in _query(store_url, sql)}
    frame = hotspots(store_url)
    for row in frame.itertuples(index=False):
        # rtol: float summation order differs between math.fsum and the database's SUM
        assert row.score_J_per_year == pytest.approx(recomputed[row.hotspot_id], rel=1e-12)


# --- atomicity, idempotency, concurrency -------------------------------------------------


def test_idempotent_same_key_writes_nothing(store_url: str, small: SyntheticRun) -> None:
    first = _write(store_url, small)
    before = _counts(store_url)
    relabelled = RunInput(
        input_hashes=small.run.input_hashes,
        parameters=dict(reversed(list(small.run.parameters.items()))),  # key order is irrelevant
        solver_version=small.run.solver_version,
        label="a second try with another label",
        timings={"solve_s": 1.0},
    )
    again = write_run(store_url, relabelled, small.tracks, small.hotspots, small.evaluations)
    assert again.run_key == first.run_key
    assert (again.run_id, again.created) == (first.run_id, False)
    assert _counts(store_url) == before
    assert runs(store_url)["label"].tolist() == [small.run.label]  # nothing replaced

    other = _write(store_url, synthetic_run(seed=1, sleepers_per_track=400, solver_version="0.2.0"))
    assert other.created
    assert other.run_key != first.run_key


def test_failure_half_way_leaves_store_unchanged(
    store_url: str, small: SyntheticRun, monkeypatch: pytest.MonkeyPatch
) -> None:
    _write(store_url, small)
    before_counts = _counts(store_url)
    before_view = hotspots(store_url)
    before_runs = runs(store_url)

    seen_during_write: list[int] = []
    original = store_write._insert_evaluations

    def evaluations_then_fail(*args: Any, **kwargs: Any) -> None:
        original(*args, **kwargs)  # tracks, hotspots, evaluations and profiles are written...
        seen_during_write.append(len(runs(store_url)))  # ...but invisible to other connections
        raise RuntimeError("injected failure half-way through the writes")

    monkeypatch.setattr(store_write, "_insert_evaluations", evaluations_then_fail)
    with pytest.raises(RuntimeError, match="injected"):
        _write(store_url, synthetic_run(seed=3, sleepers_per_track=400))

    assert seen_during_write == [1]
    assert _counts(store_url) == before_counts
    pd.testing.assert_frame_equal(hotspots(store_url), before_view)
    pd.testing.assert_frame_equal(runs(store_url), before_runs)


def test_run_invisible_until_commit(store_url: str, small: SyntheticRun, monkeypatch: pytest.MonkeyPatch) -> None:
    seen: list[tuple[int, int]] = []
    original = store_write._insert_rankings

    def rankings_and_look(*args: Any, **kwargs: Any) -> None:
        original(*args, **kwargs)
        seen.append((len(runs(store_url)), len(hotspots(store_url))))

    monkeypatch.setattr(store_write, "_insert_rankings", rankings_and_look)
    outcome = _write(store_url, small)
    assert seen == [(0, 0)]
    assert runs(store_url)["run_id"].tolist() == [outcome.run_id]
    assert runs(store_url)["status"].tolist() == ["complete"]


def test_bad_input_is_rejected_before_writing(store_url: str, small: SyntheticRun) -> None:
    upgrade(store_url)
    orphan = [*small.evaluations[:-1], dataclasses.replace(small.evaluations[-1], section_key="nowhere")]
    with pytest.raises(StoreInputError, match="unknown hotspot 'nowhere'"):
        write_run(store_url, small.run, small.tracks, small.hotspots, orphan)
    with pytest.raises(StoreInputError, match="without any evaluation"):
        write_run(store_url, small.run, small.tracks, small.hotspots, small.evaluations[3:])
    with pytest.raises(StoreInputError, match="no TrackSummaryInput"):
        write_run(store_url, small.run, small.tracks[1:], small.hotspots, small.evaluations)
    bad = dataclasses.replace(small.evaluations[0], rms_J=float("nan"))
    with pytest.raises(StoreInputError, match="rms_J must be finite"):
        write_run(store_url, small.run, small.tracks, small.hotspots, [bad, *small.evaluations[1:]])
    design = dataclasses.replace(small.evaluations[0], traffic=None)
    with pytest.raises(StoreInputError, match="traffic class name"):
        write_run(store_url, small.run, small.tracks, small.hotspots, [design, *small.evaluations[1:]])
    elsewhere = dataclasses.replace(small.evaluations[0], track="T9")
    with pytest.raises(StoreInputError, match="its hotspot on"):
        write_run(store_url, small.run, small.tracks, small.hotspots, [elsewhere, *small.evaluations[1:]])
    with pytest.raises(StoreInputError, match="ranking names"):
        _write_ranked(store_url, small, store_write.rank(small.hotspots, small.evaluations)[1:])
    assert _counts(store_url) == dict.fromkeys(TABLES, 0)  # nothing was written


def _write_ranked(url: str, data: SyntheticRun, ranking: Any) -> Any:
    return write_run(url, data.run, data.tracks, data.hotspots, data.evaluations, ranking=ranking)


def test_one_ranking_per_run(store_url: str, small: SyntheticRun, monkeypatch: pytest.MonkeyPatch) -> None:
    """A ranking passed in is the one stored (write_run does not rank again); without one,
    write_run ranks once, and stores the same."""
    ranking = store_write.rank(small.hotspots, small.evaluations)
    calls: list[int] = []
    original = store_write.rank

    def counted(*args: Any, **kwargs: Any) -> Any:
        calls.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(store_write, "rank", counted)
    _write_ranked(store_url, small, ranking)
    assert calls == []
    stored = hotspots(store_url)
    assert stored["hotspot_key"].tolist() == [s.hotspot for s in ranking]
    assert stored["score_J_per_year"].tolist() == [s.score_J_per_year for s in ranking]
    other = synthetic_run(seed=4, sleepers_per_track=400)
    _write(store_url, other)
    assert calls == [1]
    assert hotspots(store_url)["hotspot_key"].tolist() == [s.hotspot for s in original(other.hotspots,
                                                                                        other.evaluations)]


def test_concurrent_writers_different_runs_both_succeed(store_url: str) -> None:
    """Two threads start at once on an empty store (both migrate, then write)."""
    inputs = [synthetic_run(seed=s, sleepers_per_track=300) for s in (11, 12)]
    barrier = threading.Barrier(len(inputs))
    outcomes: dict[int, Any] = {}
    errors: list[BaseException] = []

    def work(i: int) -> None:
        barrier.wait()
        try:
            outcomes[i] = _write(store_url, inputs[i])
        except BaseException as err:  # collected and re-raised in the main thread
            errors.append(err)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(inputs))]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors
    assert all(o.created for o in outcomes.values())
    assert len({o.run_id for o in outcomes.values()}) == 2
    n_eval = sum(len(d.evaluations) for d in inputs)
    assert _counts(store_url)["evaluations"] == n_eval
    for i, o in outcomes.items():
        assert len(hotspots(store_url, run=o.run_id)) == len(inputs[i].hotspots)


def test_concurrent_writers_same_run_one_wins(store_url: str) -> None:
    data = synthetic_run(seed=21, sleepers_per_track=300)
    upgrade(store_url)
    barrier = threading.Barrier(2)
    outcomes: list[Any] = []
    errors: list[BaseException] = []

    def work() -> None:
        barrier.wait()
        try:
            outcomes.append(_write(store_url, data))
        except BaseException as err:  # collected and re-raised in the main thread
            errors.append(err)

    threads = [threading.Thread(target=work) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors, errors
    assert sorted(o.created for o in outcomes) == [False, True]
    assert len({o.run_id for o in outcomes}) == 1
    assert _counts(store_url)["runs"] == 1
    assert _counts(store_url)["evaluations"] == len(data.evaluations)


# --- migrations ---------------------------------------------------------------------------


def test_upgrade_downgrade_upgrade(store_url: str, small: SyntheticRun) -> None:
    assert upgrade(store_url) == head_revision()
    assert upgrade(store_url) == head_revision()  # a second upgrade does nothing
    _write(store_url, small)
    engine = sa.create_engine(store_url, poolclass=sa.pool.NullPool)
    try:
        inspector = sa.inspect(engine)
        assert set(TABLES) <= set(inspector.get_table_names())
        assert {"hotspot_ranking", "network_ranking"} <= set(inspector.get_view_names())
        assert downgrade(store_url) is None
        inspector = sa.inspect(engine)
        assert set(inspector.get_table_names()) <= {"alembic_version"}
        assert inspector.get_view_names() == []
    finally:
        engine.dispose()
    with pytest.raises(StoreSchemaError, match="db upgrade"):
        hotspots(store_url)
    assert upgrade(store_url) == head_revision()
    assert hotspots(store_url).empty


def test_models_match_migrations(store_url: str) -> None:
    from alembic.autogenerate import compare_metadata
    from alembic.runtime.migration import MigrationContext

    upgrade(store_url)
    engine = sa.create_engine(store_url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            diff = compare_metadata(MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata)
    finally:
        engine.dispose()
    assert diff == []


# --- report and CLI ----------------------------------------------------------------------


def test_report_files(store_url: str, tmp_path: Path) -> None:
    data = synthetic_run(seed=5, lines=1, tracks_per_line=2, sleepers_per_track=300)
    outcome = _write(store_url, data)
    out = tmp_path / "report"
    result = runner.invoke(app, ["report", "--db", store_url, "--out", str(out)])
    assert result.exit_code == 0, result.output
    folder = out / f"run-{outcome.run_id}"
    table = pd.read_csv(folder / "tracks.csv")
    assert table[["line_id", "track"]].values.tolist() == [["L001", "T1"], ["L001", "T2"]]
    assert table["n_hotspots"].tolist() == [3, 3]
    ranked = hotspots(store_url)
    worst = ranked.groupby("track")["score_J_per_year"].max()
    assert table.set_index("track")["worst_score_J_per_year"].to_dict() == pytest.approx(worst.to_dict(), rel=1e-12)
    expected_share = [t.share_degraded for t in data.tracks]
    assert table["share_degraded"].tolist() == pytest.approx(expected_share)
    assert len(pd.read_csv(folder / "hotspots.csv")) == len(data.hotspots)
    # the line's pooled statistics equal those of all its sleepers taken together
    (line,) = pd.read_csv(folder / "lines.csv").to_dict(orient="records")
    every = np.concatenate([t.profile_stiffness_MN_per_m for t in data.tracks])
    assert line["n_hotspots"] == 6
    assert line["stiffness_mean_MN_per_m"] == pytest.approx(every.mean(), rel=1e-12)
    assert line["stiffness_cov"] == pytest.approx(every.std() / every.mean(), rel=1e-9)
    assert line["stiffness_min_MN_per_m"] == pytest.approx(every.min(), rel=1e-12)
    for name in ("L001_T1.png", "L001_T2.png"):
        png = (folder / name).read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(png) > 10_000


def test_runs_command(store_url: str, small: SyntheticRun) -> None:
    outcome = _write(store_url, small)
    result = runner.invoke(app, ["runs", "--db", store_url, "--json"])
    assert result.exit_code == 0, result.output
    (record,) = json.loads(result.stdout)
    assert record["run_id"] == outcome.run_id
    assert record["status"] == "complete"
    assert record["n_evaluations"] == len(small.evaluations)
    assert record["duration_s"] == pytest.approx(
        (small.run.finished_at - small.run.started_at).total_seconds()  # type: ignore[operator]
    )
    table = runner.invoke(app, ["runs", "--db", store_url])
    assert table.exit_code == 0
    assert outcome.run_key[:12] in table.stdout


def test_db_upgrade_command(store_url: str) -> None:
    result = runner.invoke(app, ["db", "upgrade", "--db", store_url])
    assert result.exit_code == 0, result.output
    assert f"revision {head_revision()}" in result.stdout
    assert runner.invoke(app, ["hotspots", "--db", store_url, "--json"]).stdout.strip() == "[]"


def test_read_commands_on_store_without_schema(store_url: str) -> None:
    if store_url.startswith("sqlite"):
        Path(sa.make_url(store_url).database or "").touch()  # an empty file
    result = runner.invoke(app, ["hotspots", "--db", store_url])
    assert result.exit_code == 2
    assert "no trackdeg schema" in result.output
    assert "trackdeg db upgrade" in result.output


def test_documented_queries_run(store_url: str, small: SyntheticRun) -> None:
    """Every ```sql block of docs/STORE.md runs on this database and returns rows."""
    import re

    doc = (Path(__file__).resolve().parent.parent / "docs" / "STORE.md").read_text(encoding="utf-8")
    queries = re.findall(r"```sql\n(.*?)```", doc, flags=re.DOTALL)
    assert len(queries) >= 4
    _write(store_url, small)
    engine = sa.create_engine(store_url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            results = [(q, conn.execute(sa.text(q.strip().rstrip(";"))).all()) for q in queries]
    finally:
        engine.dispose()
    for query, rows in results:
        if re.search(r"NOT (e\.)?converged", query):
            assert rows == []  # every synthetic evaluation converged
        else:
            assert rows, query
    top10 = results[0][1]
    assert [r.rank for r in top10] == list(range(1, 11))


def test_evaluations_and_profiles_round_trip(store_url: str, small: SyntheticRun) -> None:
    outcome = _write(store_url, small)
    frame = evaluations(store_url, with_profiles=True)
    assert len(frame) == len(small.evaluations)
    assert (frame["run_id"] == outcome.run_id).all()
    stored = {(r["hotspot_key"], r["traffic"]): r for r in frame.to_dict(orient="records")}
    for e in small.evaluations:
        row = stored[(e.section_key, e.traffic)]
        assert row["sleeper"] == e.sleepers.tolist()
        # JSON keeps doubles exactly (shortest repr round-trips)
        assert row["energy_J"] == e.energy_J.tolist()
        # DD_i = E_{i+1} - E_i (Eq. 45): one fewer than the supports
        assert row["dd_J"] == np.diff(e.energy_J).tolist()
        assert len(row["dd_J"]) == len(row["sleeper"]) - 1
        assert row["profile_chainage_m"] == e.chainage_m.tolist()
        assert row["achieved_tolerance"] == e.error_estimate
        assert (row["mdd_J"], row["mdd_sleeper"], row["mdd_chainage_m"]) == (e.mdd_J, e.mdd_sleeper, e.mdd_chainage_m)
        assert row["converged"] is True
    plain = evaluations(store_url)
    assert "dd_J" not in plain.columns
    assert len(plain) == len(small.evaluations)


def test_run_without_hotspots_is_a_run(store_url: str) -> None:
    """A healthy network: tracks but no hotspots. The run is stored; its ranking is empty."""
    data = synthetic_run(seed=9, lines=1, tracks_per_line=1, hotspots_per_track=0, sleepers_per_track=200)
    assert data.hotspots == []
    outcome = _write(store_url, data)
    assert outcome.created
    assert runs(store_url)["n_hotspots"].tolist() == [0]
    assert hotspots(store_url).empty
    assert _counts(store_url)["tracks"] == 1


def test_unknown_schema_revision_is_refused(store_url: str, small: SyntheticRun) -> None:
    upgrade(store_url)
    engine = sa.create_engine(store_url, poolclass=sa.pool.NullPool)
    try:
        with engine.begin() as conn:
            conn.execute(sa.text("UPDATE alembic_version SET version_num = '9999_future'"))
    finally:
        engine.dispose()
    with pytest.raises(StoreSchemaError, match="does not know"):
        _write(store_url, small)
    result = runner.invoke(app, ["db", "upgrade", "--db", store_url])
    assert result.exit_code == 2
    assert "9999_future" in result.output
    assert runner.invoke(app, ["hotspots", "--db", store_url]).exit_code == 2


def test_network_ranking_takes_each_track_from_its_latest_run(store_url: str, small: SyntheticRun) -> None:
    first = _write(store_url, small)  # lines L001 and L002
    relook = synthetic_run(seed=2, lines=1, sleepers_per_track=400)  # L001 re-assessed later
    second = _write(store_url, relook)
    network = network_hotspots(store_url)
    assert tuple(network.columns) == NETWORK_RANKING_COLUMNS
    assert set(zip(network["line_id"], network["run_id"], strict=True)) == {
        ("L001", second.run_id),
        ("L002", first.run_id),
    }
    expected = len(relook.hotspots) + sum(h.line_id == "L002" for h in small.hotspots)
    assert network["network_rank"].tolist() == list(range(1, expected + 1))
    assert network["score_J_per_year"].is_monotonic_decreasing
    only = network_hotspots(store_url, line="L002", top=2)
    assert set(only["line_id"]) == {"L002"}
    assert len(only) == 2
    result = runner.invoke(app, ["hotspots", "--db", store_url, "--network", "--json"])
    assert result.exit_code == 0, result.output
    assert [r["network_rank"] for r in json.loads(result.stdout)] == network["network_rank"].tolist()
    clash = runner.invoke(app, ["hotspots", "--db", store_url, "--network", "--run", "1"])
    assert clash.exit_code == 2


def test_downgrade_one_revision_keeps_data(store_url: str, small: SyntheticRun) -> None:
    _write(store_url, small)
    before = hotspots(store_url)
    assert downgrade(store_url, "0001") == "0001"
    engine = sa.create_engine(store_url, poolclass=sa.pool.NullPool)
    try:
        views = set(sa.inspect(engine).get_view_names())
    finally:
        engine.dispose()
    assert views == {"hotspot_ranking"}
    with pytest.raises(StoreSchemaError, match="revision 0001"):
        hotspots(store_url)  # readers want the newest schema
    assert upgrade(store_url) == head_revision()
    pd.testing.assert_frame_equal(hotspots(store_url), before)


def test_concurrent_writer_processes(store_url: str) -> None:
    """Two processes (not threads) write different runs at the same moment; both succeed."""
    import multiprocessing

    from trackdeg.testing.store_runs import write_synthetic_run_in_step

    upgrade(store_url)
    # fork: the children start at once, with trackdeg already imported (Linux; no
    # connections are open in the parent: every store call opens and closes its own)
    ctx = multiprocessing.get_context("fork")
    barrier = ctx.Barrier(2)
    results = ctx.Queue()
    size = {"lines": 4, "hotspots_per_track": 25, "sleepers_per_track": 300}
    procs = [
        ctx.Process(target=write_synthetic_run_in_step, args=(store_url, seed, barrier, results), kwargs=size)
        for seed in (31, 32)
    ]
    for p in procs:
        p.start()
    outcomes = [results.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
    assert all(len(o) == 3 and o[2] is True for o in outcomes), outcomes
    assert len({o[1] for o in outcomes}) == 2
    assert _counts(store_url)["evaluations"] == 2 * 4 * 2 * 25 * 3
