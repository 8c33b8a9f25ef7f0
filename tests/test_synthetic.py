"""Synthetic networks: structure, reproducibility, and detection recall of injected hotspots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from trackdeg.errors import ParameterError
from trackdeg.io.problems import ProblemLog
from trackdeg.io.readers import iter_profile, read_operations, read_profile
from trackdeg.network.sections import analyse_track
from trackdeg.testing import synthetic
from trackdeg.testing.synthetic import (
    PARQUET_ROW_GROUP_ROWS,
    PROFILE_COLUMNS,
    SPREAD_COV,
    ZONE_CLASSES,
    synthesize_network,
    write_network,
)
from trackdeg.units import N_PER_M_PER_MN_PER_M

SAMPLE = Path(__file__).resolve().parents[1] / "data" / "sample"


def detected(profile_path: Path) -> dict[tuple[str, str], list[tuple[int, int]]]:
    log = ProblemLog(str(profile_path))
    out = {t.key: [(h.first_sleeper, h.last_sleeper) for h in analyse_track(t).hotspots]
           for t in iter_profile(profile_path, log=log)}
    assert log.ok, log.errors[:5]
    return out


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_recall_of_injected_hotspots_r_le_half(tmp_path: Path, seed: int) -> None:
    """Every injected hotspot with all r <= 0.5 is found at exactly its sleepers."""
    paths = write_network(tmp_path, km=12.0, seed=seed)
    truth = json.loads(paths["truth"].read_text(encoding="utf-8"))
    found = detected(paths["profile"])
    severe = [h for h in truth["hotspots"] if max(h["r"]) <= 0.5]
    assert len(severe) >= 10
    for h in severe:
        assert (h["first_sleeper"], h["last_sleeper"]) in found[(h["line_id"], h["track"])], h


def test_network_structure_and_reproducibility() -> None:
    a = synthesize_network(8.0, seed=5)
    b = synthesize_network(8.0, seed=5)
    pd.testing.assert_frame_equal(a.profile, b.profile)
    assert a.truth == b.truth
    assert not synthesize_network(8.0, seed=6).profile.equals(a.profile)
    # ~1667 sleepers per km at 0.6 m, a bit fewer where the spacing is 0.65 m
    assert 8.0 * 1000 / 0.65 * 0.95 < len(a.profile) < 8.0 * 1000 / 0.6 * 1.05
    assert a.profile.groupby(["line_id", "track"]).ngroups >= 3
    ops = a.operations
    assert set(ops["traffic"]) == {"freight", "intercity", "high_speed"}
    assert set(ops.loc[ops["traffic"] == "high_speed", "speed_kmh"]) == {300.0}
    assert {"up", "down"} <= set(ops["direction"])
    zones = [z for t in a.truth["tracks"] for z in t["zones"]]
    assert {z["class"] for z in zones} <= {c[0] for c in ZONE_CLASSES}
    assert len({z["class"] for z in zones}) >= 3
    assert all(SPREAD_COV[0] <= z["cov"] <= SPREAD_COV[1] for z in zones)
    assert {z.get("transition_to_next") for z in zones} >= {"ramp", "step"}
    n2 = [h["n_degraded"] for h in a.truth["hotspots"]]
    assert 1 in n2
    assert max(n2) > 1


def test_injected_r_is_what_the_profile_shows() -> None:
    net = synthesize_network(4.0, seed=2)
    prof = net.profile.set_index(["line_id", "track", "sleeper"])["support_stiffness_MN_per_m"]
    for h in net.truth["hotspots"]:
        k = prof.loc[(h["line_id"], h["track"])]
        hot = k.loc[h["first_sleeper"]:h["last_sleeper"]].to_numpy()
        around = np.r_[k.loc[h["first_sleeper"] - 25:h["first_sleeper"] - 1].to_numpy(),
                       k.loc[h["last_sleeper"] + 1:h["last_sleeper"] + 25].to_numpy()]
        # the measured r differs from the injected one by the local spread (CoV <= 20 %)
        assert hot / np.median(around) == pytest.approx(h["r"], rel=0.4)


def test_write_network_round_trips_through_the_contract(tmp_path: Path) -> None:
    paths = write_network(tmp_path, km=3.0, seed=9)
    ops, ops_meta = read_operations(paths["operations"])
    data, meta = read_profile(paths["profile"], ops_meta["tracks"])
    net = synthesize_network(3.0, seed=9)
    assert len(data) == len(net.profile)
    assert np.allclose(data["ballast_stiffness"], net.profile["support_stiffness_MN_per_m"] * N_PER_M_PER_MN_PER_M)
    assert not [w for w in meta["warnings"] if w.column != "support_stiffness_MN_per_m"]
    with pytest.raises(ParameterError):
        synthesize_network(0.0)


def test_bundled_sample_is_small_valid_and_consistent() -> None:
    files = {p.name: p for p in SAMPLE.iterdir()}
    assert {"profile.csv", "operations.csv", "truth.json"} <= set(files)
    assert sum(p.stat().st_size for p in files.values()) < 2_000_000
    _, ops_meta = read_operations(files["operations.csv"])
    _, meta = read_profile(files["profile.csv"], ops_meta["tracks"])
    truth = json.loads(files["truth.json"].read_text(encoding="utf-8"))
    found = detected(files["profile.csv"])
    for h in truth["hotspots"]:
        if max(h["r"]) <= 0.5:
            assert (h["first_sleeper"], h["last_sleeper"]) in found[(h["line_id"], h["track"])]
    assert set(meta["tracks"]) == set(ops_meta["tracks"])


# -- the Parquet profile ---------------------------------------------------------------------
def row_groups(path: Path) -> list[pd.DataFrame]:
    import pyarrow.parquet as pq

    pf = pq.ParquetFile(path)
    return [pf.read_row_group(i).to_pandas() for i in range(pf.num_row_groups)]


def test_parquet_profile_holds_the_csv_rows_one_row_group_per_track(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    csv = write_network(tmp_path / "csv", km=6.0, seed=3)
    par = write_network(tmp_path / "par", km=6.0, seed=3, profile_format="parquet")
    assert par["profile"].name == "profile.parquet"
    assert not (tmp_path / "par" / "profile.csv").exists()
    # operations and truth are the same files whatever the profile's format
    assert par["operations"].read_bytes() == csv["operations"].read_bytes()
    assert par["truth"].read_bytes() == csv["truth"].read_bytes()
    schema = pq.read_schema(par["profile"])
    assert schema.names == list(PROFILE_COLUMNS)
    assert [schema.field(c).type for c in PROFILE_COLUMNS] == [pa.string(), pa.string(), pa.int64(),
                                                               pa.float64(), pa.float64()]
    assert schema.metadata[b"seed"] == b"3"
    # one row group per track, in the file order of the CSV
    groups = row_groups(par["profile"])
    raw = pd.read_csv(csv["profile"], dtype={"line_id": str, "track": str})
    keys = list(dict.fromkeys(zip(raw["line_id"], raw["track"], strict=True)))
    assert len(keys) >= 3
    assert [(g["line_id"].iloc[0], g["track"].iloc[0]) for g in groups] == keys
    assert all(g[["line_id", "track"]].nunique().tolist() == [1, 1] for g in groups)
    # the same rows and values, exactly, through the contract's reader
    _, ops_meta = read_operations(csv["operations"])
    data_csv, meta_csv = read_profile(csv["profile"], ops_meta["tracks"])
    data_par, meta_par = read_profile(par["profile"], ops_meta["tracks"])
    pd.testing.assert_frame_equal(data_par, data_csv, check_exact=True)
    assert meta_par["tracks"] == meta_csv["tracks"]
    assert meta_par["n_rows"] == meta_csv["n_rows"] == len(raw)
    assert [w.message for w in meta_par["warnings"]] == [w.message for w in meta_csv["warnings"]]


def test_a_track_longer_than_a_row_group_is_split(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(synthetic, "PARQUET_ROW_GROUP_ROWS", 1000)
    paths = write_network(tmp_path, km=4.0, seed=2, profile_format="parquet")
    groups = row_groups(paths["profile"])
    sizes = [len(g) for g in groups]
    assert max(sizes) == 1000 < sum(sizes)
    assert all(g[["line_id", "track"]].nunique().tolist() == [1, 1] for g in groups)  # never two tracks
    whole = pd.concat(groups, ignore_index=True)
    pd.testing.assert_frame_equal(whole, synthesize_network(4.0, seed=2).profile, check_dtype=False)
    assert detected(paths["profile"]) == detected(write_network(tmp_path / "csv", km=4.0, seed=2)["profile"])


def test_write_network_refuses_an_unknown_format(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="profile_format"):
        write_network(tmp_path / "x", km=1.0, profile_format="xml")
    assert not (tmp_path / "x").exists()


def test_cli_synth_parquet_gives_the_csv_sections(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from trackdeg.cli import app

    runner = CliRunner()
    for fmt in ("csv", "parquet"):
        res = runner.invoke(app, ["synth", str(tmp_path / fmt), "--km", "2", "--seed", "5", "--format", fmt])
        assert res.exit_code == 0, res.output
        assert sorted(p.name for p in (tmp_path / fmt).iterdir()) == ["operations.csv", f"profile.{fmt}", "truth.json"]
    default = runner.invoke(app, ["synth", str(tmp_path / "default"), "--km", "2", "--seed", "5"])
    assert default.exit_code == 0, default.output
    assert (tmp_path / "default" / "profile.csv").read_bytes() == (tmp_path / "csv" / "profile.csv").read_bytes()
    bad = runner.invoke(app, ["synth", str(tmp_path / "bad"), "--format", "xml"])
    assert bad.exit_code == 2
    assert not (tmp_path / "bad").exists()
    help_text = runner.invoke(app, ["synth", "--help"], terminal_width=200).output
    assert "row group per track" in help_text
    assert f"{PARQUET_ROW_GROUP_ROWS:,}" in help_text
    sections = {}
    for fmt in ("csv", "parquet"):
        res = runner.invoke(app, ["sections", str(tmp_path / fmt / f"profile.{fmt}"),
                                  str(tmp_path / fmt / "operations.csv"), "--json"])
        assert res.exit_code == 0, res.output
        sections[fmt] = json.loads(res.stdout)
    assert len(sections["csv"]) >= 3
    assert sections["parquet"] == sections["csv"]


def test_parquet_network_gives_the_csv_ranking(tmp_path: Path) -> None:
    """``evaluate_network`` (what ``trackdeg run --no-prefect`` runs) on the two formats of one
    network: the same hotspots, ranks and scores, exactly."""
    from trackdeg.pipeline.orchestrator import evaluate_network
    from trackdeg.store import hotspots

    stored = {}
    for fmt in ("csv", "parquet"):
        files = write_network(tmp_path / fmt, km=1.0, seed=1, profile_format=fmt)
        url = f"sqlite:///{tmp_path / f'{fmt}.db'}"
        result = evaluate_network(files["profile"], files["operations"], url, tmp_path / "out", recordings=False)
        assert result.n_evaluations > 0
        stored[fmt] = hotspots(url)[["hotspot_key", "rank", "score_J_per_year", "mdd_J"]]
    assert len(stored["csv"]) >= 2
    pd.testing.assert_frame_equal(stored["parquet"], stored["csv"], check_exact=True)
