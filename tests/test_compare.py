"""Physical hotspots, campaigns and history (issue 15) on two real runs of the sample network
(:mod:`campaign_data`): one row per physical hotspot, ``trackdeg compare``, the
``hotspot_history`` view, and an older store migrated with its runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pandas as pd
import pytest
import sqlalchemy as sa
from typer.testing import CliRunner

from campaign_data import NEW_AT, REPAIRED, WORSE, campaigns
from trackdeg.cli.app import app
from trackdeg.errors import ParameterError
from trackdeg.network.campaigns import CampaignHotspot, PriorityThresholds, classify, compare_campaigns, trends
from trackdeg.network.ranking import TrafficLoad, rank_hotspots
from trackdeg.store import hotspots
from trackdeg.store.migrate import downgrade, head_revision, upgrade
from trackdeg.units import DAYS_PER_YEAR

runner = CliRunner()


def _sql(url: str, query: str, **params: object) -> pd.DataFrame:
    engine = sa.create_engine(url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            return pd.DataFrame(conn.execute(sa.text(query), params).mappings().all())
    finally:
        engine.dispose()


# --- pure functions ------------------------------------------------------------------------


def test_physical_score_sums_directions_and_classes() -> None:
    loads = [TrafficLoad("A/1/5-6/up", "A", "1", "ic", 1.0, 0.5, 100.0, "up", "A/1/5-6"),
             TrafficLoad("A/1/5-6/up", "A", "1", "fr", 2.0, 0.5, 10.0, "up", "A/1/5-6"),
             TrafficLoad("A/1/5-6/down", "A", "1", "ic", 3.0, 0.5, 100.0, "down", "A/1/5-6"),
             TrafficLoad("A/1/9-9/up", "A", "1", "ic", 1.0, 0.5, 100.0, "up", "A/1/9-9")]
    first, second = rank_hotspots(loads)
    assert first.physical == "A/1/5-6"
    assert first.score_J_per_year == pytest.approx((100 + 20 + 300) * DAYS_PER_YEAR, rel=1e-15)
    assert (first.worst_traffic, first.worst_direction, first.hotspot) == ("ic", "down", "A/1/5-6/down")
    assert (first.direction_count, first.sections) == (2, ("A/1/5-6/down", "A/1/5-6/up"))
    assert (second.rank, second.rank_in_track, second.direction_count) == (2, 2, 1)
    with pytest.raises(ParameterError, match="two sections in direction"):
        rank_hotspots([*loads, TrafficLoad("A/1/5-6/x", "A", "1", "zz", 1.0, 0.5, 1.0, "up", "A/1/5-6")])


def test_classify_and_match_overlapping_spans() -> None:
    assert classify(100.0, 109.0) == "unchanged"
    assert classify(100.0, 111.0) == "worse"
    assert classify(100.0, 80.0) == "better"
    assert (classify(None, 5.0), classify(5.0, None)) == ("new", "gone")
    a = [CampaignHotspot("L", "1", 10, 12, 100.0), CampaignHotspot("L", "1", 50, 50, 10.0),
         CampaignHotspot("L", "2", 10, 12, 7.0)]
    # 10-12 grew into two pieces 11-11 and 12-14 (one change), 50 is gone, 80 is new; L/2 unchanged
    b = [CampaignHotspot("L", "1", 11, 11, 60.0), CampaignHotspot("L", "1", 12, 14, 90.0),
         CampaignHotspot("L", "1", 80, 80, 1.0), CampaignHotspot("L", "2", 10, 12, 7.0)]
    changes = compare_campaigns(a, b)
    assert [(c.track, c.first_sleeper, c.last_sleeper, c.status) for c in changes] == [
        ("1", 10, 14, "worse"), ("1", 50, 50, "gone"), ("1", 80, 80, "new"), ("2", 10, 12, "unchanged")]
    assert changes[0].score_b_J_per_year == 150.0
    assert trends(a, b) == ["worse", "worse", "new", "unchanged"]


def test_priority_bands() -> None:
    bands = PriorityThresholds(urgent_J_per_year=2.0, plan_J_per_year=1.0)
    assert [bands.band(v) for v in (3.0, 2.0, 1.5, 1.0, 0.5)] == ["urgent", "urgent", "plan", "plan", "monitor"]
    with pytest.raises(ParameterError, match="above"):
        PriorityThresholds(urgent_J_per_year=1.0, plan_J_per_year=2.0)


# --- the two sample campaigns --------------------------------------------------------------


def test_one_row_per_physical_hotspot() -> None:
    c = campaigns()
    frame = hotspots(c.url, run=c.run_a)
    assert not frame.duplicated(["line_id", "track", "first_sleeper"]).any()
    # as many rows as `trackdeg sections` finds physical hotspots (it lists one per direction)
    result = runner.invoke(app, ["sections", str(c.profile_a), str(c.operations), "--json", "--n1", "5", "--n3", "5"])
    assert result.exit_code == 0, result.output
    sections = json.loads(result.stdout)
    physical = {(s["line_id"], s["track"], s["first_sleeper"], s["last_sleeper"]) for s in sections}
    assert len(sections) > len(physical)  # L001/1 runs both ways: two sections per hotspot
    assert len(frame) == len(physical)
    assert set(zip(frame["line_id"], frame["track"], frame["first_sleeper"], frame["last_sleeper"],
                   strict=True)) == physical
    both = frame[(frame["line_id"] == "L001") & (frame["track"] == "1")]
    assert (both["direction_count"] == 2).all()
    assert (frame.drop(both.index)["direction_count"] == 1).all()
    assert frame["rank"].tolist() == list(range(1, len(frame) + 1))
    # the stored score is the sum over both directions and every class (hotspot_evaluations)
    evals = _sql(c.url, 'SELECT e.line_id, e.track, e.first_sleeper, e."mdd_J" * v.axles_per_day * 365 AS s '
                 "FROM hotspot_evaluations AS e JOIN evaluations AS v ON v.run_id = e.run_id "
                 "AND v.traffic = e.traffic JOIN hotspots AS h ON h.id = v.hotspot_id "
                 "AND h.hotspot_key = e.hotspot_key "
                 "WHERE e.run_id = :r", r=c.run_a)
    summed = evals.groupby(["line_id", "track", "first_sleeper"])["s"].sum()
    for row in frame.itertuples():
        assert row.score_J_per_year == pytest.approx(summed[(row.line_id, row.track, row.first_sleeper)], rel=1e-12)
    # chainage end and length: from the profile (sleepers 0.6 m apart in the sample)
    assert (frame["chainage_end_m"] >= frame["chainage_m"]).all()
    assert (frame["length_m"] == (frame["chainage_end_m"] - frame["chainage_m"] + 0.6).round(3)).all()
    # network_ranking follows: one row per physical hotspot of each track's latest run
    network = _sql(c.url, "SELECT line_id, track, first_sleeper, run_id FROM network_ranking")
    assert not network.duplicated(["line_id", "track", "first_sleeper"]).any()
    assert set(network["run_id"]) == {c.run_b}


def test_compare_reports_exactly_the_changes() -> None:
    c = campaigns()
    result = runner.invoke(app, ["compare", "--db", c.url, str(c.run_a), str(c.run_b), "--json"])
    assert result.exit_code == 0, result.output
    records = json.loads(result.stdout)
    assert all(list(r) == ["line_id", "track", "first_sleeper", "last_sleeper", "status", "score_a_J_per_year",
                           "score_b_J_per_year"] for r in records)
    status = {(r["line_id"], r["track"], r["first_sleeper"], r["last_sleeper"]): r for r in records}
    assert status[REPAIRED]["status"] == "gone"
    assert status[REPAIRED]["score_b_J_per_year"] is None
    assert status[WORSE]["status"] == "worse"
    assert status[WORSE]["score_b_J_per_year"] > 1.1 * status[WORSE]["score_a_J_per_year"]
    new = (*NEW_AT, NEW_AT[2])
    assert status[new]["status"] == "new"
    assert status[new]["score_a_J_per_year"] is None
    rest = {k: r["status"] for k, r in status.items() if k not in (REPAIRED, WORSE, new)}
    assert rest
    assert set(rest.values()) == {"unchanged"}
    assert len(hotspots(c.url, run=c.run_a)) == len(rest) + 2
    # the table view says the same in words; a bad run is exit 2
    table = runner.invoke(app, ["compare", "--db", c.url, str(c.run_a), str(c.run_b)])
    assert table.exit_code == 0
    assert f"1 new, 1 worse, 0 better, {len(rest)} unchanged, 1 gone" in table.stdout
    assert runner.invoke(app, ["compare", "--db", c.url, str(c.run_a), "999"]).exit_code == 2


def test_history_view_shows_both_campaigns() -> None:
    c = campaigns()
    history = _sql(c.url, "SELECT * FROM hotspot_history ORDER BY line_id, track, first_sleeper, campaign")
    assert {"run_id", "measured_on", "line_id", "track", "first_sleeper", "last_sleeper",
            "score_J_per_year"} <= set(history.columns)
    current = hotspots(c.url, run=c.run_b)
    assert len(history) == 2 * len(current)  # every hotspot as it stands, in both campaigns
    for _, group in history.groupby(["line_id", "track", "first_sleeper"]):
        assert group["run_id"].tolist() == [c.run_a, c.run_b]
        assert [str(d) for d in group["measured_on"]] == ["2026-03-01", "2026-09-01"]
    new = history[(history["line_id"] == NEW_AT[0]) & (history["first_sleeper"] == NEW_AT[2])]
    assert new["score_J_per_year"].isna().tolist() == [True, False]
    cli = runner.invoke(app, ["history", "--db", c.url, "--json", "--line", "L001"])
    assert cli.exit_code == 0
    assert {r["line_id"] for r in json.loads(cli.stdout)} == {"L001"}


def test_hotspots_command_shows_the_trend() -> None:
    c = campaigns()
    result = runner.invoke(app, ["hotspots", "--db", c.url, "--json"])
    assert result.exit_code == 0, result.output
    trend = {(r["line_id"], r["track"], r["first_sleeper"]): r["trend"] for r in json.loads(result.stdout)}
    assert trend[WORSE[:3]] == "worse"
    assert trend[NEW_AT] == "new"
    first = json.loads(runner.invoke(app, ["hotspots", "--db", c.url, "--json", "--run", str(c.run_a)]).stdout)
    assert {r["trend"] for r in first} == {None}  # the first campaign has nothing to compare with
    table = runner.invoke(app, ["hotspots", "--db", c.url])
    assert "trend" in table.stdout.splitlines()[1]


def test_older_store_with_runs_is_migrated(tmp_path: Path) -> None:
    """A store at revision 0003 (one ranking row per direction) holding both campaigns is
    upgraded to one row per physical hotspot, equal to what the writer stores today."""
    c = campaigns()
    path = tmp_path / "old.db"
    shutil.copy(c.url.removeprefix("sqlite:///"), path)
    url = f"sqlite:///{path}"
    current = {r: hotspots(c.url, run=r) for r in (c.run_a, c.run_b)}
    counts = "SELECT id, n_hotspots FROM runs ORDER BY id"
    track_counts = "SELECT id, n_hotspots FROM tracks ORDER BY id"
    physical_counts, physical_track_counts = _sql(url, counts), _sql(url, track_counts)
    assert downgrade(url, "0003") == "0003"
    old = _sql(url, "SELECT run_id, line_id, track, first_sleeper, direction FROM hotspot_ranking")
    assert old.duplicated(["run_id", "line_id", "track", "first_sleeper"]).any()  # per direction
    # 0003 counted sections; the upgrade counts physical hotspots again, as the writer does
    assert (_sql(url, counts)["n_hotspots"] > physical_counts["n_hotspots"]).any()
    assert upgrade(url) == head_revision()
    pd.testing.assert_frame_equal(_sql(url, counts), physical_counts)
    pd.testing.assert_frame_equal(_sql(url, track_counts), physical_track_counts)
    for run_id, before in current.items():
        after = hotspots(url, run=run_id)
        # an old run does not hold the measured chainage of a hotspot's last sleeper: the
        # migration takes it from a `down` section's profile (exact), else an `up` one's, laid
        # out at the design spacing (within the input contract's 25 % of it per sleeper step)
        ends = ["chainage_end_m", "length_m"]
        pd.testing.assert_frame_equal(after.drop(columns=ends), before.drop(columns=ends))
        down = after["direction_count"].eq(2) | after["worst_direction"].eq("down")
        pd.testing.assert_frame_equal(after.loc[down, ends], before.loc[down, ends])
        tolerance = 0.25 * 0.6 * (after["n_degraded"] - 1) + 1e-9
        assert ((after["chainage_end_m"] - before["chainage_end_m"]).abs() <= tolerance).all()
        assert (~down).any()  # the sample's up-only tracks exercise the approximation
