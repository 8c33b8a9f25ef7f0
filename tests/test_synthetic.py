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
from trackdeg.testing.synthetic import SPREAD_COV, ZONE_CLASSES, synthesize_network, write_network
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
