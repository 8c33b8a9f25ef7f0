"""``trackdeg worklist`` (issue 15): the work list of a run in rank order with priority band and
trend, as CSV, JSON and RFC 7946 GeoJSON (validated by the ``geojson`` package), on stdout or
written atomically; and the campaign inputs of ``trackdeg run`` (``--measured-on``, the profile's
``measured_on`` and coordinates)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import geojson
import pytest
from typer.testing import CliRunner

from campaign_data import NEW_AT, REPAIRED, WORSE, campaigns
from trackdeg.cli.app import app
from trackdeg.errors import InputError
from trackdeg.io.profile_extras import read_profile_extras
from trackdeg.store import hotspots

runner = CliRunner()

COLUMNS = ["rank", "priority", "line_id", "track", "first_sleeper", "last_sleeper", "chainage_start_m",
           "chainage_end_m", "length_m", "n_degraded", "min_r", "worst_traffic", "worst_direction",
           "direction_count", "score_J_per_year", "trend", "previous_score_J_per_year", "previous_run_id",
           "run_id", "measured_on", "hotspot_id"]


def _invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_csv_in_rank_order_with_bands_and_trend() -> None:
    c = campaigns()
    code, out, err = _invoke("worklist", "--db", c.url, "--urgent", "3e6", "--plan", "1.5e6")
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO(out)))
    assert list(rows[0]) == COLUMNS
    ranked = hotspots(c.url, run=c.run_b)
    assert [int(r["rank"]) for r in rows] == ranked["rank"].tolist()  # the latest run, rank order
    assert {r["run_id"] for r in rows} == {str(c.run_b)}
    assert {r["measured_on"] for r in rows} == {"2026-09-01"}
    for r in rows:
        score = float(r["score_J_per_year"])
        assert r["priority"] == ("urgent" if score >= 3e6 else "plan" if score >= 1.5e6 else "monitor")
    assert {r["priority"] for r in rows} == {"urgent", "plan", "monitor"}
    # the trend agrees with `trackdeg compare` of the previous campaign
    compare = json.loads(_invoke("compare", "--db", c.url, str(c.run_a), str(c.run_b), "--json")[1])
    status = {(x["line_id"], x["track"], x["first_sleeper"]): x["status"] for x in compare}
    for r in rows:
        assert r["trend"] == status[(r["line_id"], r["track"], int(r["first_sleeper"]))]
        assert r["previous_run_id"] == str(c.run_a)
    by_place = {(r["line_id"], r["track"], int(r["first_sleeper"])): r for r in rows}
    assert by_place[WORSE[:3]]["trend"] == "worse"
    assert by_place[NEW_AT]["trend"] == "new"
    assert REPAIRED[:3] not in by_place
    assert by_place[NEW_AT]["previous_score_J_per_year"] == ""
    assert {r["direction_count"] for r in rows if (r["line_id"], r["track"]) == ("L001", "1")} == {"2"}
    # the first campaign: no earlier one, so no trend
    first = json.loads(_invoke("worklist", "--db", c.url, "--run", str(c.run_a), "--format", "json")[1])
    assert {r["trend"] for r in first} == {None}


def test_json_and_atomic_out(tmp_path: Path) -> None:
    c = campaigns()
    code, out, _ = _invoke("worklist", "--db", c.url, "--format", "json")
    records = json.loads(out)
    assert code == 0
    assert [list(r) for r in records[:1]] == [COLUMNS]
    target = tmp_path / "list.json"
    code, out, err = _invoke("worklist", "--db", c.url, "--format", "json", "--out", str(target))
    assert code == 0
    assert out == ""
    assert "hotspot(s)" in err
    assert json.loads(target.read_text()) == records
    assert [p.name for p in tmp_path.iterdir()] == ["list.json"]  # no temporary file left
    missing = tmp_path / "no" / "such" / "list.csv"
    code, _, err = _invoke("worklist", "--db", c.url, "--out", str(missing))
    assert code == 2
    assert "cannot write" in err
    assert not missing.parent.exists()


def _validated(text: str) -> dict:
    obj = geojson.loads(text)
    assert obj.is_valid, obj.errors()
    for feature in obj["features"]:
        assert feature.is_valid, feature.errors()
    return json.loads(text)


def test_geojson_from_the_profile_coordinates() -> None:
    c = campaigns()
    code, out, err = _invoke("worklist", "--db", c.url, "--format", "geojson")
    assert code == 0, err
    collection = _validated(out)
    ranked = hotspots(c.url, run=c.run_b)
    assert collection["type"] == "FeatureCollection"
    assert len(collection["features"]) == len(ranked)
    coords = read_profile_extras(c.profile_b).coordinates
    for feature, row in zip(collection["features"], ranked.itertuples(), strict=True):
        props = feature["properties"]
        assert (props["rank"], props["first_sleeper"], props["last_sleeper"]) == (
            row.rank, row.first_sleeper, row.last_sleeper)
        expected = coords[(row.line_id, row.track)].of(row.first_sleeper, row.last_sleeper)
        geometry = feature["geometry"]
        if row.first_sleeper == row.last_sleeper:
            assert geometry["type"] == "Point"
            assert geometry["coordinates"] == pytest.approx(list(expected[0]), abs=1e-9)
        else:
            assert geometry["type"] == "LineString"
            flat = [v for p in geometry["coordinates"] for v in p]
            assert flat == pytest.approx([v for p in expected for v in p], abs=1e-9)
        assert set(COLUMNS) <= set(props)


def test_geojson_needs_coordinates_or_a_geometry_file(tmp_path: Path) -> None:
    c = campaigns()
    # campaign A's profile has no coordinates: exit 2 saying what is needed
    code, out, err = _invoke("worklist", "--db", c.url, "--run", str(c.run_a), "--format", "geojson",
                             "--out", str(tmp_path / "a.geojson"))
    assert code == 2
    assert out == ""
    assert not (tmp_path / "a.geojson").exists()
    assert "longitude_deg" in err
    assert "--geometry" in err
    # a geometry file measured in chainage places them by linear referencing
    code, out, err = _invoke("worklist", "--db", c.url, "--run", str(c.run_a), "--format", "geojson",
                             "--geometry", str(c.geometry))
    assert code == 0, err
    collection = _validated(out)
    ranked = hotspots(c.url, run=c.run_a)
    assert len(collection["features"]) == len(ranked)
    coords = read_profile_extras(c.profile_b).coordinates  # the same line, from its sleepers
    for feature, row in zip(collection["features"], ranked.itertuples(), strict=True):
        first = feature["geometry"]["coordinates"]
        first = first if feature["geometry"]["type"] == "Point" else first[0]
        expected = coords[(row.line_id, row.track)].of(row.first_sleeper, row.first_sleeper)[0]
        assert first == pytest.approx(list(expected), abs=2e-6)  # within ~0.2 m of the sleeper
    # a bad geometry file: exit 2 naming the file, feature and field
    bad = tmp_path / "bad.geojson"
    bad.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"line_id": "L001", "track": "1", "chainage_start_m": 5.0},
         "geometry": {"type": "LineString", "coordinates": [[5, 52], [5.1, 52]]}}]}))
    code, _, err = _invoke("worklist", "--db", c.url, "--format", "geojson", "--geometry", str(bad))
    assert code == 2
    assert "bad.geojson" in err
    assert "feature 0" in err
    assert "chainage_end_m" in err


def test_bad_options_exit_2() -> None:
    c = campaigns()
    assert _invoke("worklist", "--db", c.url, "--format", "xml")[0] == 2
    assert _invoke("worklist", "--db", c.url, "--run", "999")[0] == 2
    code, _, err = _invoke("worklist", "--db", c.url, "--urgent", "1", "--plan", "2")
    assert code == 2
    assert "plan" in err
    assert _invoke("worklist", "--db", c.url, "--geometry", str(c.geometry))[0] == 2  # not with csv


def test_profile_campaign_columns(tmp_path: Path) -> None:
    c = campaigns()
    extras = read_profile_extras(c.profile_b)
    assert extras.measured_on is None
    assert set(extras.coordinates) == {("L001", "1"), ("L001", "2"),
                                                                     ("L002", "1"), ("L002", "2")}
    lines = c.profile_b.read_text().splitlines()
    head = lines[0] + ",measured_on"
    dated = [head] + [f"{line},2026-09-01" for line in lines[1:]]
    good = tmp_path / "dated.csv"
    good.write_text("\n".join(dated) + "\n")
    assert str(read_profile_extras(good).measured_on) == "2026-09-01"
    broken = list(dated)
    broken[5] = broken[5].replace("2026-09-01", "2026-09-02")
    broken[7] = broken[7].replace("2026-09-01", "2026-02-30")
    fields = broken[9].split(",")
    fields[-2] = ""  # a longitude without its latitude
    broken[9] = ",".join(fields)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(broken) + "\n")
    with pytest.raises(InputError) as info:
        read_profile_extras(bad)
    rows = {(p.row, p.column) for p in info.value.problems}
    assert rows == {(6, "measured_on"), (8, "measured_on"), (10, "latitude_deg")}


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_campaign_columns_read_in_chunks_give_what_one_read_gives(tmp_path: Path, fmt: str) -> None:
    """The optional columns are read a few rows at a time: the same date and coordinates as one
    read, and each problem still located at its row across chunk boundaries."""
    import numpy as np
    import pandas as pd

    c = campaigns()
    lines = c.profile_b.read_text().splitlines()
    dated = [lines[0] + ",measured_on"] + [f"{line},2026-09-01" for line in lines[1:]]
    path = tmp_path / "dated.csv"
    path.write_text("\n".join(dated) + "\n")
    if fmt == "parquet":
        frame = pd.read_csv(path, dtype={"line_id": str, "track": str, "measured_on": str})
        path = tmp_path / "dated.parquet"
        frame.to_parquet(path, index=False)
    whole, parts = read_profile_extras(path), read_profile_extras(path, chunk_rows=3)
    assert parts.measured_on == whole.measured_on
    assert set(parts.coordinates) == set(whole.coordinates)
    assert len(whole.coordinates) == 4
    for key, coords in whole.coordinates.items():
        np.testing.assert_array_equal(parts.coordinates[key].sleeper, coords.sleeper)
        np.testing.assert_array_equal(parts.coordinates[key].longitude_deg, coords.longitude_deg)
        np.testing.assert_array_equal(parts.coordinates[key].latitude_deg, coords.latitude_deg)
    if fmt == "csv":
        broken = list(dated)
        broken[5] = broken[5].replace("2026-09-01", "2026-09-02")  # rows 6 and 8: the 2nd and 3rd chunk
        broken[7] = broken[7].replace("2026-09-01", "2026-02-30")
        bad = tmp_path / "bad.csv"
        bad.write_text("\n".join(broken) + "\n")
        problems = []
        for chunk_rows in (3, 100_000):
            with pytest.raises(InputError) as info:
                read_profile_extras(bad, chunk_rows=chunk_rows)
            problems.append({(p.row, p.column, p.message) for p in info.value.problems})
        assert problems[0] == problems[1]
        assert {(row, column) for row, column, _ in problems[0]} == {(6, "measured_on"), (8, "measured_on")}


def test_run_refuses_a_bad_campaign_date(tmp_path: Path) -> None:
    c = campaigns()
    db = tmp_path / "x.db"
    code, _, err = _invoke("run", str(c.profile_b), str(c.operations), "--no-prefect", "--db", f"sqlite:///{db}",
                           "--measured-on", "2026-13-01", "--out", str(tmp_path / "out"))
    assert code == 2
    assert "--measured-on" in err
    assert not db.exists()
    code, _, err = _invoke("run", str(c.profile_b), str(c.operations), "--no-prefect", "--db", f"sqlite:///{db}",
                           "--threshold", "1.5", "--out", str(tmp_path / "out"))
    assert code == 2
    assert "threshold" in err
    assert not db.exists()


def test_version_help_and_run_json() -> None:
    from trackdeg.cli.run import result_json
    from trackdeg.pipeline.results import NetworkResult

    code, out, _ = _invoke("--version")
    assert code == 0
    assert out.startswith("trackdeg ")
    assert "solver" in out
    for command in (["--help"], ["run", "--help"], ["hotspots", "--help"], ["worklist", "--help"],
                    ["report", "--help"], ["sections", "--help"]):
        code, out, _ = _invoke(*command)
        assert code == 0, command
        assert "<bool>" not in out, command
    assert "--measured-on" in _invoke("run", "--help")[1]
    assert "--merge-gap" in _invoke("run", "--help")[1]
    result = NetworkResult(3, "ab" * 32, True, 2, 6, [{"rank": 1, "score_J_per_year": 1.5e6, "min_r": 0.4}], None,
                           {"solve_s": 1.25}, [{"line_id": "L1", "hotspots": 1}])
    payload = json.loads(result_json(result))
    assert payload["run_id"] == 3
    assert payload["top"][0]["rank"] == 1
    assert payload["timings_s"] == {"solve_s": 1.25}
    assert payload["recordings"] is None
    assert payload["lines"] == [{"line_id": "L1", "hotspots": 1}]


def test_speed_is_stored_rounded() -> None:
    c = campaigns()
    import sqlalchemy as sa

    engine = sa.create_engine(c.url, poolclass=sa.pool.NullPool)
    try:
        with engine.connect() as conn:
            speeds = {row[0] for row in conn.execute(sa.text("SELECT DISTINCT speed_kmh FROM evaluations"))}
    finally:
        engine.dispose()
    assert speeds == {80.0, 140.0, 300.0}


def test_run_json_end_to_end_is_clean_json(tmp_path: Path) -> None:
    """``trackdeg run --json``: stdout is one JSON document (no progress bar, no table) whose
    top hotspots are the store's ranking."""
    from trackdeg.testing.synthetic import write_network

    files = write_network(tmp_path / "net", 1.0, 3)
    db = tmp_path / "j.db"
    code, out, err = _invoke("run", "--no-prefect", "--json", str(files["profile"]), str(files["operations"]),
                             "--db", f"sqlite:///{db}", "--out", str(tmp_path / "out"))
    assert code == 0, err
    payload = json.loads(out)
    stored = hotspots(f"sqlite:///{db}", run=payload["run_id"])
    assert [h["rank"] for h in payload["top"]] == list(stored["rank"][: len(payload["top"])])
    assert [h["score_J_per_year"] for h in payload["top"]] == list(stored["score_J_per_year"][: len(payload["top"])])
    assert set(payload["recordings"]) == {"mcap", "rrd", "rrd_parts"}
    assert payload["recordings"]["rrd_parts"] == []  # a small run's recording is one file


def test_run_writes_a_large_recording_in_parts(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A run with more evaluations than RRD_PART_EVALUATIONS (here lowered to 4) publishes its
    Rerun recording as the first file and part files beside it: ``--json`` lists them under
    ``recordings.rrd_parts``, each part passes the Rerun reader, together they hold every
    stored hotspot, and the plain output names them."""
    from trackdeg.io import recordings as rec
    from trackdeg.io.recordings import rerun as rerun_writer
    from trackdeg.testing.synthetic import write_network

    monkeypatch.setattr(rerun_writer, "RRD_PART_EVALUATIONS", 4)
    files = write_network(tmp_path / "net", 4.0, 3)
    db = tmp_path / "p.db"
    out_dir = tmp_path / "out"
    code, out, err = _invoke("run", "--no-prefect", "--json", str(files["profile"]), str(files["operations"]),
                             "--db", f"sqlite:///{db}", "--out", str(out_dir))
    assert code == 0, err
    payload = json.loads(out)
    parts = [Path(p) for p in payload["recordings"]["rrd_parts"]]
    first = Path(payload["recordings"]["rrd"])
    assert payload["n_evaluations"] > 8, payload["n_evaluations"]
    assert len(parts) >= 2
    assert parts == rec.rrd_parts_of(first)
    assert all(p.parent == out_dir for p in parts)
    for p in parts:
        assert rec.check_rrd(p) == 1
    contents = rec.read_rrd(first)
    ids = {int(e.split("/")[1]) for e in contents.entity_paths if e.startswith("hotspots/")}
    from trackdeg.store.read import section_ids

    assert ids == set(section_ids(f"sqlite:///{db}", payload["run_id"]).values())  # every stored section
    assert not ids <= {int(e.split("/")[1]) for e in rec.read_rrd(first, with_parts=False).entity_paths
                       if e.startswith("hotspots/")}
    code, text, err = _invoke("run", "--no-prefect", str(files["profile"]), str(files["operations"]),
                              "--db", f"sqlite:///{db}", "--out", str(out_dir))
    assert code == 0, err
    assert f"rrd parts: {len(parts)} more file(s)" in text
